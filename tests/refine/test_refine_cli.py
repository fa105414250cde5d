"""`refineany3d refine` on real data: the Point-GNN KITTI results over their KITTI frames (KITTI
folder in -> KITTI folder out) and the same predictions as an Omni3D results JSON."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from refineany3d.cli import main
from refineany3d.errors import DataError
from refineany3d.io import (
    kitti_results_dir_to_predictions,
    kitti_root_to_omni3d,
    load_omni3d,
    save_omni3d,
    save_results,
)
from refineany3d.refine.predictions import default_intrinsics, load_dataset, refine_predictions

DEPTH_FIELDS = {"center_cam", "bbox3D", "depth", "refine"}


@pytest.fixture(scope="module")
def pr653(kitti_roots, tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("pr653")
    ds = kitti_root_to_omni3d(kitti_roots["pr653"])
    save_omni3d(ds, d / "pr653.json")
    return {"dir": d, "dataset": d / "pr653.json", "root": kitti_roots["pr653"], "ds": ds}


def rows(folder: Path) -> dict[str, list[list[str]]]:
    return {
        p.stem: [ln.split() for ln in p.read_text().splitlines() if ln.strip()] for p in sorted(folder.glob("*.txt"))
    }


def too_far_copy(src: Path, dest: Path, scale: float = 1.25) -> Path:
    """The result folder with every box's location pushed 25% farther: Point-GNN's (LiDAR) depths
    are close enough that geometric fitting answers <depth_ok>, which leaves them where they are."""
    dest.mkdir()
    for p in sorted(src.glob("*.txt")):
        lines = []
        for ln in p.read_text().splitlines():
            t = ln.split()
            if t and t[0] != "DontCare":
                t[11:14] = [f"{float(v) * scale:.2f}" for v in t[11:14]]
            lines.append(" ".join(t) + "\n")
        (dest / p.name).write_text("".join(lines))
    return dest


def test_kitti_folder_in_kitti_folder_out(pr653, pointgnn_dir, tmp_path, capsys):
    out = tmp_path / "refined"
    pointgnn_dir = too_far_copy(pointgnn_dir, tmp_path / "pointgnn_far")
    rc = main(
        [
            "refine",
            "--pred",
            str(pointgnn_dir),
            "--dataset",
            str(pr653["dataset"]),
            "--image-root",
            str(pr653["root"]),
            "--model",
            "geometric",
            "--out",
            str(out),
            "--trace",
            str(tmp_path / "trace.parquet"),
            "--viz",
            str(tmp_path / "viz"),
        ]
    )
    assert rc == 0
    summary = capsys.readouterr().out
    assert "left out (000008)" in summary  # frame 000008 is not in this root: reported, not refined
    before, after = rows(pointgnn_dir), rows(out)
    assert set(after) == set(before) - {"000008"}
    n_moved = 0
    for stem, new_rows in after.items():
        assert len(new_rows) == len(before[stem])
        for old, new in zip(before[stem], new_rows):
            assert old[:11] == new[:11] and old[14:] == new[14:]  # every non-location token verbatim
            loc0, loc1 = np.array(old[11:14], float), np.array(new[11:14], float)
            n_moved += not np.allclose(loc0, loc1, atol=0.006)
            h = float(old[8])
            c0, c1 = loc0 - [0, h / 2, 0], loc1 - [0, h / 2, 0]  # geometric centres (cam0)
            assert (
                np.linalg.norm(np.cross(c0 + [0.06, 0, 0], c1 + [0.06, 0, 0])) / np.linalg.norm(c0) < 0.02
            )  # same ray
    assert n_moved >= 1
    trace = pq.read_table(tmp_path / "trace.parquet").to_pylist()
    assert len(trace) == sum(len(v) for v in after.values()) and {t["backend"] for t in trace} == {"geometric-fit"}
    assert all(len(t["depths"]) == t["n_calls"] + 1 and t["K_source"] == "dataset" for t in trace)
    assert len(list((tmp_path / "viz").glob("*.png"))) == 3  # frames with predictions: 000001, 000002, 000004


def test_omni3d_results_in_same_format_out(pr653, pointgnn_dir, tmp_path):
    preds, _ = kitti_results_dir_to_predictions(pointgnn_dir, pr653["ds"], only_dataset_frames=True)
    save_results(preds, tmp_path / "pred.json")
    s = refine_predictions(
        tmp_path / "pred.json", pr653["dataset"], pr653["root"], "always-ok", tmp_path / "ok.json", progress=False
    )
    assert s["objects"] == len(preds) and s["moved"] == 0
    s = refine_predictions(
        tmp_path / "pred.json", pr653["dataset"], pr653["root"], "geometric", tmp_path / "out.json", progress=False
    )
    out = json.loads((tmp_path / "out.json").read_text())
    assert len(out) == len(preds) == s["objects"]
    for p, q in zip(preds, out):
        assert {k for k in q if q[k] != p.get(k)} <= DEPTH_FIELDS and q["refine"]["backend"] == "geometric-fit"
        c0, c1 = np.array(p["center_cam"]), np.array(q["center_cam"])
        np.testing.assert_allclose(c1, c0 * q["depth"] / p["depth"], rtol=1e-9)
        assert q["refine"]["depth_in"] == p["depth"] and q["refine"]["K"] == "dataset"


def test_default_intrinsics_when_the_dataset_has_none(pr653, pointgnn_dir, tmp_path):
    raw = json.loads(pr653["dataset"].read_text())
    for im in raw["images"]:
        if im["id"] == 4:
            del im["K"]
    (tmp_path / "noK.json").write_text(json.dumps(raw))
    ds, source = load_dataset(tmp_path / "noK.json", pr653["root"])
    assert source[4] == "default" and source[1] == "dataset"
    im4 = ds.image_by_id()[4]
    np.testing.assert_allclose(im4["K"], default_intrinsics(1242, 375))
    assert default_intrinsics(1242, 375)[0].tolist() == [1242.0, 0.0, 620.5]
    preds, _ = kitti_results_dir_to_predictions(pointgnn_dir, load_omni3d(pr653["dataset"]), only_dataset_frames=True)
    save_results(preds, tmp_path / "pred.json")
    refine_predictions(
        tmp_path / "pred.json",
        tmp_path / "noK.json",
        pr653["root"],
        "always-ok",
        tmp_path / "o.json",
        trace=tmp_path / "t.parquet",
        progress=False,
    )
    got = {(q["image_id"], q["refine"]["K"]) for q in json.loads((tmp_path / "o.json").read_text())}
    assert got == {(1, "dataset"), (2, "dataset"), (4, "default")}


def test_bad_inputs_are_errors_naming_the_record(pr653, pointgnn_dir, tmp_path, capsys):
    preds, _ = kitti_results_dir_to_predictions(pointgnn_dir, pr653["ds"], only_dataset_frames=True)
    preds[2]["image_id"] = 999
    save_results(preds, tmp_path / "pred.json")
    with pytest.raises(DataError, match=r"prediction\[2\].*image_id 999"):
        refine_predictions(
            tmp_path / "pred.json", pr653["dataset"], pr653["root"], "always-ok", tmp_path / "o.json", progress=False
        )
    assert (
        main(
            [
                "refine",
                "--pred",
                str(pointgnn_dir),
                "--dataset",
                str(pr653["dataset"]),
                "--image-root",
                str(pr653["root"]),
                "--model",
                "always-ok",
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    assert "must be a folder" in capsys.readouterr().err
    assert (
        main(
            [
                "refine",
                "--pred",
                str(tmp_path / "pred.json"),
                "--dataset",
                str(pr653["dataset"]),
                "--image-root",
                str(pr653["root"]),
                "--model",
                "nonsense",
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )

"""The refine stage's library function (refineany3d.refine.files) on a tiny generated street set:
detector predictions, auto-labels and a KITTI-style LiDAR prediction file, each refined by real
(trivial or geometric) backends and written back with a trace; the refined label datasets that
`retrain` trains on; every input object accounted for in the summary."""

from __future__ import annotations

import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from refineany3d.autolabel.run import autolabel_files
from refineany3d.config import AutolabelConfig, Params
from refineany3d.errors import DataError
from refineany3d.io import Omni3DDataset, load_omni3d, load_results, make_prediction
from refineany3d.io.omni3d import annotation_box
from refineany3d.refine.files import backend_slug, refine_stage, refined_dataset


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict:
    from refineany3d.synth import generate, resolve_preset

    root = tmp_path_factory.mktemp("synth_refine_files")
    generate(root, resolve_preset("tiny"), seed=5, workers=1, regimes=("street",), progress=False)
    train = sorted((root / "Omni3D").glob("*_train.json"))
    test = sorted((root / "Omni3D").glob("*_test.json"))
    al = root / "autolabels"
    autolabel_files(AutolabelConfig(image_root=str(root)), train + test, train, root, al, progress=False)
    det = root / "detections"
    det.mkdir()
    for f in test:  # the auto-labeler's boxes stand in for a detector's: any Omni3D results file
        shutil.copy(al / f"{f.stem}_results.json", det / f.name)
    kitti = root / "kitti"
    kitti.mkdir()
    shutil.copy(test[0], kitti / "lidar.json")
    shutil.copy(al / f"{test[0].stem}_results.json", kitti / "lidar_pred.json")
    return {"root": root, "train": train, "test": test, "al": al, "det": det, "kitti": kitti}


def params_for(world, model="geometric", kitti_backends=("always-ok", "geometric")) -> Params:
    return Params.from_dict(
        {
            "detector": {"image_root": str(world["root"])},
            "refine": {"model": model, "kitti_backends": list(kitti_backends), "chunk": 8},
            "autolabel": {"refine_backend": "always-ok"},
            "kitti": {"roots": {"lidar": str(world["root"])}, "results": {"lidar": "unused-here"}},
        }
    )


def test_refine_stage_writes_every_group_with_a_trace_and_counts_every_object(world, tmp_path):
    pics = tmp_path / "pictures"
    s = refine_stage(
        params_for(world), world["test"], world["train"], world["det"], world["al"], world["kitti"], tmp_path, pics
    )
    for f in world["test"]:
        n_in = len(load_results(world["det"] / f.name)[0])
        out, _ = load_results(tmp_path / "detections" / f.name)
        assert len(out) == n_in == s["detections"][f.stem]["objects"] > 0
        assert all(p["refine"]["backend"] == "geometric-fit" for p in out)
        trace = pq.read_table(tmp_path / "detections" / f"{f.stem}_trace.parquet")
        assert trace.num_rows == n_in and set(trace.column_names) >= {"tokens", "depths", "depth_out"}
    assert sum(v["moved"] for v in s["detections"].values()) > 0  # geometric fitting moves the lifted boxes
    for f in world["train"] + world["test"]:  # always-ok: every auto-label kept where it was
        line = s["autolabels"][f.stem]
        assert line["moved"] == 0 and line["first_ok_pct"] == 100.0 and line["labels"] == line["objects"]
        assert load_omni3d(tmp_path / "autolabels" / f.name).info["refined"] is True
    rows = s["kitti"]["lidar"]
    assert set(rows) == {"always-ok", "geometric"}
    assert rows["always-ok"]["first_ok_pct"] == 100.0 and rows["always-ok"]["median_rel_move"] == 0.0
    assert rows["geometric"]["first_ok_pct"] < 100.0 and rows["geometric"]["median_rel_move"] > 0
    assert (tmp_path / "kitti" / "lidar__geometric.json").is_file()
    assert rows["geometric"]["pictures"] == "lidar__geometric"
    n_images = len({p["image_id"] for p in load_results(world["kitti"] / "lidar_pred.json")[0]})
    assert len(list((pics / "lidar__geometric").glob("*.png"))) == n_images > 0  # one before / after per frame


def test_refine_stage_names_the_missing_input(world, tmp_path):
    empty = tmp_path / "nothing"
    empty.mkdir()
    p = params_for(world)
    with pytest.raises(DataError, match="stage detect"):
        refine_stage(p, world["test"], world["train"], empty, world["al"], world["kitti"], tmp_path / "o1")
    with pytest.raises(DataError, match="stage autolabel"):
        refine_stage(p, world["test"], world["train"], world["det"], empty, world["kitti"], tmp_path / "o2")
    with pytest.raises(DataError, match="convert_kitti"):
        refine_stage(p, world["test"], world["train"], world["det"], world["al"], empty, tmp_path / "o3")


def test_backend_slug_is_a_file_name():
    assert backend_slug("gainhead:models/gain_head/seed0.json") == "gainhead_seed0"
    assert backend_slug("models/decision.onnx") == "decision"
    assert backend_slug("always-ok") == "always_ok"


def test_refined_dataset_moves_each_label_to_its_refined_box_and_needs_all_of_them(world):
    labels = load_omni3d(world["al"] / world["train"][0].name)
    preds = []
    for a in labels.annotations:
        b = annotation_box(a)
        preds.append(
            make_prediction(
                a["image_id"],
                a["category_id"],
                a["category_name"],
                b.with_depth(b.depth * 1.1),
                1.0,
                np.array([0, 0, 10, 10]),
                ann_id=a["id"],
                refine={"tokens": ["<depth_farther><step_small>"]},
            )
        )
    out, info = refined_dataset(labels, preds)
    assert info["moved"] == len(labels.annotations)
    assert out.annotations[0]["center_cam"][2] == pytest.approx(1.1 * labels.annotations[0]["center_cam"][2])
    with pytest.raises(DataError, match="no refined prediction"):
        refined_dataset(labels, preds[1:])
    assert isinstance(out, Omni3DDataset)

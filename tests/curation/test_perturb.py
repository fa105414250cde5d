"""Stage `perturb`: fixed crop per annotation, targets = slots, the dz sign convention, determinism,
re-sampling / rejection, resume by shard, bad rows as rejects, the distribution, the stage CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from refineany3d.actions import SLOTS, target_action
from refineany3d.config import FilterConfig, Params, PerturbConfig
from refineany3d.curation.filter import REJECT_SCHEMA, filter_files, write_parquet
from refineany3d.curation.perturb import (
    MANIFEST,
    SAMPLE_SCHEMA,
    SAMPLES_PART,
    read_crop,
    render_row,
    run_perturb,
    shard_name,
)
from refineany3d.errors import DataError
from refineany3d.geometry import Box3D, Camera
from refineany3d.render import CropTransform, crop_image, render_sample

from .conftest import image_record, make_annotation, textured_image, write_dataset

REPO = Path(__file__).resolve().parents[2]
CFG = PerturbConfig(shard_size=3, workers=1, contact_sheet_objects=2)


def run(inp: Path, out: Path, cfg: PerturbConfig = CFG) -> dict:
    return run_perturb(
        inp,
        out / "crops",
        out / "samples.parquet",
        out / "rejects.parquet",
        out / "dist.json",
        out / "sheet.png",
        cfg,
        progress=False,
    )


@pytest.fixture(scope="module")
def done(kept_parquet, tmp_path_factory) -> tuple[Path, dict, list[dict]]:
    out = tmp_path_factory.mktemp("perturb_out")
    metrics = run(kept_parquet, out)
    return out, metrics, pq.read_table(out / "samples.parquet").to_pylist()


def test_nine_samples_per_annotation_one_per_slot_sharing_one_crop(done, kept_parquet):
    out, metrics, rows = done
    kept = pq.read_table(kept_parquet).to_pylist()
    assert len(rows) == 9 * len(kept) and metrics["n_sample_rejects"] == 0
    for ann in kept:
        mine = [r for r in rows if r["ann_id"] == ann["ann_id"]]
        assert [r["slot"] for r in mine] == list(range(9))
        assert {r["crop_path"] for r in mine} == {f"{shard_name(mine[0]['shard'])}/{ann['ann_id']}.jpg"}
        assert len({(r["crop_x0"], r["crop_y0"], r["crop_scale"], r["crop_size"]) for r in mine}) == 1
        box2d = ann["bbox2D_tight"]
        expected = CropTransform.around_box(box2d, 1.5, 336)
        assert CropTransform.from_dict(mine[0]) == expected  # from the unperturbed 2D box, margin 1.5
    assert pq.read_table(out / "samples.parquet").schema.equals(SAMPLE_SCHEMA)


def test_crop_file_is_the_image_crop_and_renders_with_the_shared_function(done, kept_parquet):
    out, _, rows = done
    row = rows[0]
    ann = next(a for a in pq.read_table(kept_parquet).to_pylist() if a["ann_id"] == row["ann_id"])
    import cv2

    image = cv2.cvtColor(cv2.imread(str(Path(ann["image_root"]) / ann["file_path"])), cv2.COLOR_BGR2RGB)
    crop = read_crop(out / "crops", row["crop_path"])
    direct = crop_image(image, CropTransform.from_dict(row))
    assert crop.shape == (336, 336, 3) and np.abs(crop.astype(int) - direct).mean() < 3  # JPEG q95
    box = Box3D(row["center_cam"], row["dimensions"], row["R_cam"])
    expected = render_sample(crop, CropTransform.from_dict(row), box, np.reshape(row["K"], (3, 3)))
    np.testing.assert_array_equal(render_row(row, out / "crops"), expected)


def test_targets_match_slots_and_dz_sign_convention(done):
    _, _, rows = done
    for r in rows:
        slot = SLOTS[r["slot"]]
        assert target_action(r["r"]) == slot.action
        assert r["target_tokens"] == slot.action.tokens
        assert (r["target_direction"], r["target_magnitude"]) == (
            int(slot.action.direction),
            int(slot.action.magnitude),
        )
        assert slot.lo <= r["r"] <= slot.hi
        assert r["delta_z"] == pytest.approx(r["r"] * r["s_obj"])
        assert r["depth"] == pytest.approx(r["gt_depth"] + r["delta_z"])
        # along the camera ray: the perturbed centre is the GT centre scaled by d'/d
        np.testing.assert_allclose(r["center_cam"], np.array(r["gt_center_cam"]) * r["depth"] / r["gt_depth"])
        if r["target_direction"] == -1:  # +dz: the box was pushed too far -> move closer
            assert r["delta_z"] > 0 and r["depth"] > r["gt_depth"]
        elif r["target_direction"] == 1:  # -dz: too close -> move farther
            assert r["delta_z"] < 0 and r["depth"] < r["gt_depth"]
        else:
            assert abs(r["r"]) < 0.10
    assert all(r["r"] == 0.0 for r in rows if r["slot"] == 6)


def test_distribution_is_the_schedules(done):
    out, metrics, _ = done
    written = json.loads((out / "dist.json").read_text())
    assert written["n_samples"] == metrics["n_samples"] == 72
    for tokens, d in written["tokens"].items():
        expected = 3 / 9 if tokens == "<depth_ok>" else 1 / 9
        assert d["share"] == pytest.approx(expected, abs=1e-6) and d["expected_share"] == pytest.approx(
            expected, abs=1e-6
        )
    assert set(written["slots"].values()) == {8}
    assert (out / "sheet.png").stat().st_size > 10_000


def test_same_seed_gives_identical_output_and_another_seed_does_not(kept_parquet, done, tmp_path):
    out, _, rows = done
    run(kept_parquet, tmp_path / "again", replace(CFG, shard_size=5))  # different sharding, same samples
    again = pq.read_table(tmp_path / "again" / "samples.parquet").drop_columns(["shard", "crop_path"])
    assert again.equals(pq.read_table(out / "samples.parquet").drop_columns(["shard", "crop_path"]))
    first = rows[0]
    a = (out / "crops" / first["crop_path"]).read_bytes()
    b = (tmp_path / "again" / "crops" / f"00000/{first['ann_id']}.jpg").read_bytes()
    assert a == b  # the crop JPEG is byte-identical
    run(kept_parquet, tmp_path / "other", replace(CFG, seed=1))
    other = pq.read_table(tmp_path / "other" / "samples.parquet")
    assert other.column("r").to_pylist() != [r["r"] for r in rows]


def close_object_table(tmp_path: Path, z: float, focal: float = 60.0) -> Path:
    """One 2 m cube at depth z on the optical axis (corners at z +- 1), through the filter;
    a wide-angle camera keeps the close cube inside the image."""
    root = tmp_path / "near"
    cam = Camera(np.array([[focal, 0, 320.0], [0, focal, 240.0], [0, 0, 1]]), 640, 480)
    ann = make_annotation(1, 1, Box3D([0.0, 0.0, z], [2.0, 2.0, 2.0], np.eye(3)), cam)
    path = write_dataset(root, "Near", "train", [image_record(1, "img/1.png", cam)], [ann], {1: textured_image(3)})
    res = filter_files([path], root, FilterConfig())
    assert res.kept.num_rows == 1
    return write_parquet(res.kept, tmp_path / "near.parquet")


def test_behind_camera_draws_are_resampled(tmp_path):
    # z = 3, s_obj = 2: slot 5 (r in [-1.5, -0.8]) puts a corner behind the camera when r <= -1.0
    out = tmp_path / "o"
    metrics = run(close_object_table(tmp_path, 3.0), out, replace(CFG, max_attempts=200))
    rows = pq.read_table(out / "samples.parquet").to_pylist()
    assert len(rows) == 9 and metrics["n_sample_rejects"] == 0
    slot5 = next(r for r in rows if r["slot"] == 5)
    assert -1.0 < slot5["r"] <= -0.8
    assert all(Box3D(r["center_cam"], r["dimensions"], r["R_cam"]).corners()[:, 2].min() > 0 for r in rows)
    # seed 0 draws a behind-camera r first for this annotation (about 71% of slot 5's range does)
    assert slot5["attempts"] >= 2 and metrics["resampled_samples"] >= 1
    assert all(r["attempts"] == 1 for r in rows if r["slot"] != 5)


def test_impossible_slots_become_rejects_with_the_reason(tmp_path):
    # z = 1.5, s_obj = 2: every farther/medium or farther/large draw has a corner behind the camera
    out = tmp_path / "o"
    metrics = run(close_object_table(tmp_path, 1.5), out, replace(CFG, max_attempts=5))
    rows = pq.read_table(out / "samples.parquet").to_pylist()
    rejects = pq.read_table(out / "rejects.parquet").to_pylist()
    assert {r["sample_id"] for r in rejects} == {"1_4", "1_5"}
    assert all(
        r["stage"] == "perturb" and "5 draws rejected" in r["reason"] and "behind the camera" in r["reason"]
        for r in rejects
    )
    assert sorted(r["slot"] for r in rows) == [0, 1, 2, 3, 6, 7, 8]
    assert metrics["n_sample_rejects"] == 2 and metrics["reject_reasons"] == {"behind_the_camera": 2}
    assert len(rows) + len(rejects) == 9


def test_degenerate_wireframes_are_rejected(tmp_path):
    out = tmp_path / "o"
    run(close_object_table(tmp_path, 6.0, focal=200.0), out, replace(CFG, min_wireframe_px=400.0, max_attempts=3))
    rejects = pq.read_table(out / "rejects.parquet").to_pylist()
    assert rejects and all("degenerate wireframe" in r["reason"] for r in rejects)


def test_bad_rows_become_rejects_not_crashes(kept_parquet, tmp_path):
    t = pq.read_table(kept_parquet)
    rows = t.to_pylist()
    rows[0]["center_cam"] = [float("nan"), 0.8, 11.0]  # NaN box
    rows[1]["file_path"] = "images/synth/gone.png"  # missing image file
    rows[2]["bbox2D_tight"] = [-1.0] * 4  # no tight box: crop on bbox2D_proj
    bad = write_parquet(pa.Table.from_pylist(rows, schema=t.schema), tmp_path / "bad.parquet")
    m = run(bad, tmp_path / "o")
    rejects = {r["ann_id"]: r for r in pq.read_table(tmp_path / "o" / "rejects.parquet").to_pylist()}
    assert (
        "invalid annotation" in rejects[rows[0]["ann_id"]]["reason"] and "NaN" in rejects[rows[0]["ann_id"]]["reason"]
    )
    assert (
        "image file not found" in rejects[rows[1]["ann_id"]]["reason"]
        and "gone.png" in rejects[rows[1]["ann_id"]]["reason"]
    )
    assert rejects[rows[1]["ann_id"]]["record"] == rows[1]["record"] and rejects[rows[1]["ann_id"]]["sample_id"] == ""
    samples = pq.read_table(tmp_path / "o" / "samples.parquet").to_pylist()
    proj_row = next(r for r in samples if r["ann_id"] == rows[2]["ann_id"])
    assert CropTransform.from_dict(proj_row) == CropTransform.around_box(rows[2]["bbox2D_proj"])
    assert m["n_annotation_rejects"] == 2 and m["n_annotations_with_samples"] == len(rows) - 2
    assert pq.read_table(tmp_path / "o" / "rejects.parquet").schema.equals(REJECT_SCHEMA)


def test_input_without_annotation_columns_is_a_clear_error(tmp_path):
    p = write_parquet(pa.table({"ann_id": [1, 2]}), tmp_path / "x.parquet")
    with pytest.raises(DataError, match="missing columns"):
        run(p, tmp_path / "o")


def test_judged_table_with_extra_columns_is_accepted(kept_parquet, done, tmp_path):
    t = pq.read_table(kept_parquet)
    judged = t.append_column("keep", pa.array([True] * t.num_rows)).append_column(
        "judge_json", pa.array(["{}"] * t.num_rows)
    )
    run(write_parquet(judged, tmp_path / "judged.parquet"), tmp_path / "o")
    assert pq.read_table(tmp_path / "o" / "samples.parquet").equals(pq.read_table(done[0] / "samples.parquet"))


def test_resume_after_a_kill_gives_identical_output(kept_parquet, done, tmp_path):
    out = tmp_path / "o"
    first = run(kept_parquet, out)
    reference = pq.read_table(done[0] / "samples.parquet")
    # simulated kill: shard 1 lost its outputs, shard 2 has a stale temp file and no manifest
    (out / "crops" / "00001" / SAMPLES_PART).unlink()
    (out / "crops" / "00002" / MANIFEST).unlink()
    (out / "crops" / "00002" / ".9.jpg.abcd.tmp").write_bytes(b"half a file")
    (out / "samples.parquet").unlink()
    again = run(kept_parquet, out)
    assert first["shards_skipped"] == 0 and again["shards_skipped"] == 1  # only shard 0 was intact
    assert pq.read_table(out / "samples.parquet").equals(reference)
    assert not list((out / "crops").rglob("*.tmp"))
    assert run(kept_parquet, out)["shards_skipped"] == 3


def test_a_truncated_crop_makes_its_shard_recompute(kept_parquet, tmp_path):
    out = tmp_path / "o"
    run(kept_parquet, out)
    crop = sorted((out / "crops" / "00001").glob("*.jpg"))[0]
    good = crop.read_bytes()
    crop.write_bytes(good[:100])  # e.g. a power loss before the data reached the disk
    assert run(kept_parquet, out)["shards_skipped"] == 2
    assert crop.read_bytes() == good


def test_changed_config_invalidates_finished_shards(kept_parquet, tmp_path):
    out = tmp_path / "o"
    run(kept_parquet, out)
    assert run(kept_parquet, out, replace(CFG, jpeg_quality=80))["shards_skipped"] == 0


def test_rendered_samples_option_writes_the_model_inputs(kept_parquet, tmp_path):
    out = tmp_path / "o"
    run(kept_parquet, out, replace(CFG, render_samples=True))
    row = pq.read_table(out / "samples.parquet").to_pylist()[10]
    stored = read_crop(out / "crops", row["rendered_path"])
    assert row["rendered_path"] == f"{shard_name(row['shard'])}/{row['sample_id']}.jpg"
    assert np.abs(stored.astype(int) - render_row(row, out / "crops")).mean() < 3


def test_stage_cli(kept_parquet, tmp_path):
    params = {
        "perturb": {**yaml.safe_load((REPO / "params.yaml").read_text())["perturb"], "shard_size": 4, "workers": 2}
    }
    Params.from_dict(params)  # the repo's perturb section, edited, still validates
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    o = tmp_path / "o"
    cmd = [
        sys.executable,
        "-m",
        "stages.perturb",
        "--params",
        str(tmp_path / "params.yaml"),
        "--input",
        str(kept_parquet),
        "--crops",
        str(o / "crops"),
        "--out",
        str(o / "s.parquet"),
        "--rejects",
        str(o / "r.parquet"),
        "--metrics",
        str(o / "d.json"),
        "--plot",
        str(o / "p.png"),
    ]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=True)
    assert "8 annotations -> 72 samples" in res.stdout and "in 2 shards" in res.stdout
    assert pq.read_table(o / "s.parquet").num_rows == 72 and (o / "p.png").is_file()

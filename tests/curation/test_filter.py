"""Stage `filter`: every threshold's edge, nuScenes relaxation, first failing reason, reader
rejects, records in = kept + rejected, the retention table, the stage CLI, real KITTI frames."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from refineany3d.config import FilterConfig, Params
from refineany3d.curation.filter import ANNOTATION_SCHEMA, REJECT_SCHEMA, RULE_KEYS, filter_files, run_filter
from refineany3d.errors import DataError
from refineany3d.geometry import Box3D

from .conftest import (
    TINY_EXPECTED,
    flat_annotation,
    image_record,
    make_annotation,
    textured_image,
    write_dataset,
)

REPO = Path(__file__).resolve().parents[2]

# rule key -> how its reason starts (reasons are for people; tests pin their prefixes)
REASON_PREFIX = {
    "reader": "reader: ",
    "no_id": "annotation has no integer id",
    "duplicate_id": "duplicate ann_id",
    "valid3D": "valid3D is false",
    "behind_camera": "behind the camera",
    "footprint": "2D footprint",
    "metadata_nan": "truncation/visibility not a number",
    "truncation": "truncation ",
    "visibility": "visibility ",
    "iou_tight_proj": "IoU(bbox2D_tight, bbox2D_proj)",
    "geom_truncation": "geometric truncation",
}


def rule_of(reason: str) -> str:
    hits = [k for k, p in REASON_PREFIX.items() if reason.startswith(p)]
    assert len(hits) == 1, reason
    return hits[0]


def run_one(tmp_path: Path, anns: list[dict], name: str = "SynthEdge", cfg: FilterConfig | None = None):
    """Filter one dataset file holding one real image and the given annotations."""
    root = tmp_path / name
    path = write_dataset(root, name, "train", [image_record(1, "img/1.png")], anns, {1: textured_image(1)})
    return filter_files([path], root, cfg or FilterConfig())


def verdict(res, ann_id: int) -> str:
    """'' when kept, else the rule key of its reject."""
    if ann_id in res.kept.column("ann_id").to_pylist():
        return ""
    rows = [r for r in res.rejects.to_pylist() if r["ann_id"] == ann_id]
    assert len(rows) == 1, rows
    return rule_of(rows[0]["reason"])


SQUARE = [100.0, 100.0, 200.0, 200.0]


@pytest.mark.parametrize(
    "ann, expected",
    [
        # 2D footprint >= 32 x 32 px (tight box; proj = trunc = tight so no other rule fires)
        (dict(tight=[100, 100, 132, 132], proj=[100, 100, 132, 132], trunc=[100, 100, 132, 132]), ""),
        (dict(tight=[100, 100, 131.9, 140], proj=[100, 100, 131.9, 140], trunc=[100, 100, 131.9, 140]), "footprint"),
        (dict(tight=[100, 100, 140, 131.9], proj=[100, 100, 140, 131.9], trunc=[100, 100, 140, 131.9]), "footprint"),
        (dict(), "footprint"),  # no 2D box at all
        (dict(trunc=[100, 100, 140, 140], proj=[100, 100, 140, 140]), ""),  # footprint from trunc when tight unset
        # truncation <= 0.05 (negative = unknown passes; NaN never)
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, truncation=0.05), ""),
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, truncation=0.0501), "truncation"),
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, truncation=-1.0), ""),
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, truncation=None), "metadata_nan"),
        # visibility >= 0.8
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, visibility=0.8), ""),
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, visibility=0.7999), "visibility"),
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, visibility=-1.0), ""),
        # IoU(tight, proj) > 0.85 when both are set
        (dict(tight=SQUARE, proj=[100, 100, 200, 185], trunc=[100, 100, 200, 185]), "iou_tight_proj"),
        (dict(tight=SQUARE, proj=[100, 100, 200, 185.1], trunc=[100, 100, 200, 185.1]), ""),
        # geometric truncation 1 - area(trunc) / area(proj) <= 0.05 (tight unset: IoU rule skipped)
        (dict(proj=SQUARE, trunc=[100, 100, 195, 200]), ""),
        (dict(proj=SQUARE, trunc=[100, 100, 194.99, 200]), "geom_truncation"),
        (dict(proj=[700, 100, 800, 200]), "geom_truncation"),  # proj set, nothing in view
        # 3D validity and in front of the camera
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, valid3D=False), "valid3D"),
        (dict(tight=SQUARE, proj=SQUARE, trunc=SQUARE, behind_camera=True), "behind_camera"),
        # first failing rule wins: footprint comes before visibility and truncation
        (
            dict(tight=[0, 0, 10, 10], proj=[0, 0, 10, 10], trunc=[0, 0, 10, 10], visibility=0.1, truncation=0.9),
            "footprint",
        ),
        (dict(tight=SQUARE, proj=[100, 100, 150, 150], trunc=[100, 100, 120, 150], visibility=0.1), "visibility"),
    ],
)
def test_threshold_edges_and_first_failing_rule(tmp_path, ann, expected):
    res = run_one(tmp_path, [flat_annotation(1, 1, **ann)])
    assert verdict(res, 1) == expected


def test_box_with_a_corner_behind_the_camera_is_rejected_even_without_the_flag(tmp_path):
    box = Box3D([0.0, 0.8, 0.8], [1.8, 1.5, 4.0], np.eye(3))  # centre in front; local z spans w: 0.8 +- 0.9
    ann = make_annotation(1, 1, box, behind_camera=False, bbox2D_tight=SQUARE, bbox2D_proj=SQUARE, bbox2D_trunc=SQUARE)
    res = run_one(tmp_path, [ann])
    assert verdict(res, 1) == "behind_camera"
    assert "z = -0.100" in res.rejects.column("reason")[0].as_py()


def test_nuscenes_visibility_is_relaxed_by_dataset_name(tmp_path):
    anns = [
        flat_annotation(i, 1, tight=SQUARE, proj=SQUARE, trunc=SQUARE, visibility=v)
        for i, v in ((1, 0.6), (2, 0.5999), (3, 0.7))
    ]
    nus = run_one(tmp_path, anns, name="nuScenes")
    assert [verdict(nus, i) for i in (1, 2, 3)] == ["", "visibility", ""]
    assert "(nuScenes)" in nus.rejects.column("reason")[0].as_py()
    other = run_one(tmp_path, anns, name="KITTI")
    assert [verdict(other, i) for i in (1, 2, 3)] == ["visibility", "visibility", "visibility"]


def test_unknown_metadata_fails_when_configured(tmp_path):
    anns = [flat_annotation(1, 1, tight=SQUARE, proj=SQUARE, trunc=SQUARE, visibility=-1.0)]
    assert verdict(run_one(tmp_path, anns, cfg=FilterConfig(unknown_passes=False)), 1) == "visibility"


def test_thresholds_come_from_the_config(tmp_path):
    anns = [
        flat_annotation(
            1,
            1,
            tight=[100, 100, 131.9, 140],
            proj=[100, 100, 131.9, 140],
            trunc=[100, 100, 131.9, 140],
            visibility=0.7,
        )
    ]
    assert verdict(run_one(tmp_path, anns, cfg=FilterConfig(min_footprint_px=30, min_visibility=0.7)), 1) == ""


def test_tiny_dataset_verdicts_and_records_in_equal_kept_plus_rejected(tiny_omni3d):
    res = filter_files(tiny_omni3d["files"], tiny_omni3d["root"], FilterConfig())
    got = {i: verdict(res, i) for i in TINY_EXPECTED}
    assert got == TINY_EXPECTED
    raw = sum(len(json.loads(f.read_text())["annotations"]) for f in tiny_omni3d["files"])
    ann_rejects = [r for r in res.rejects.to_pylist() if ": annotations[" in r["record"]]
    assert res.kept.num_rows + len(ann_rejects) == raw == len(TINY_EXPECTED)
    image_rejects = [r for r in res.rejects.to_pylist() if ": images[" in r["record"]]
    assert len(image_rejects) == 1 and image_rejects[0]["ann_id"] == -1
    assert set(res.rejects.column("stage").to_pylist()) == {"filter"}


def test_reader_rejects_carry_the_readers_reason_and_record(tiny_omni3d):
    res = filter_files(tiny_omni3d["files"], tiny_omni3d["root"], FilterConfig())
    by_id = {r["ann_id"]: r for r in res.rejects.to_pylist()}
    assert (
        "NaN" in by_id[8]["reason"]
        and by_id[8]["record"] == "omni3d/Omni3D/SynthTiny_train.json: annotations[7] (id 8)"
    )
    assert "missing.png" in by_id[9]["reason"] and "not found" in by_id[9]["reason"]
    assert by_id[5]["record"].endswith("annotations[4] (id 5)")


def test_kept_table_schema_follows_the_data_contract(tiny_omni3d):
    res = filter_files(tiny_omni3d["files"], tiny_omni3d["root"], FilterConfig())
    assert res.kept.schema.equals(ANNOTATION_SCHEMA) and res.rejects.schema.equals(REJECT_SCHEMA)
    doc = (REPO / "docs" / "data_contracts.md").read_text()
    section = doc.split("## `data/annotations.parquet`")[1].split("\n## ")[0]
    documented = {c for row in re.findall(r"^\| (`[^|]+)\|", section, re.M) for c in re.findall(r"`([^`]+)`", row)}
    assert documented == set(ANNOTATION_SCHEMA.names)
    row = {r["ann_id"]: r for r in res.kept.to_pylist()}[1]
    assert row["dataset"] == "SynthTiny" and row["split"] == "train" and row["file_path"] == "images/synth/10.png"
    assert row["depth"] == pytest.approx(11.0) and row["s_obj"] == pytest.approx((1.8 + 1.5 + 4.0) / 3)
    assert row["iou_tight_proj"] == pytest.approx(1.0) and row["geom_truncation"] == pytest.approx(0.0)
    assert row["footprint_source"] == "bbox2D_tight" and len(row["K"]) == 9 and len(row["R_cam"]) == 9


def test_retention_table_numbers(tiny_omni3d):
    res = filter_files(tiny_omni3d["files"], tiny_omni3d["root"], FilterConfig())
    rows = {r["dataset"]: r for r in res.retention["datasets"]}
    assert (rows["SynthTiny"]["raw"], rows["SynthTiny"]["after_geometric"]) == (15, 7)
    assert rows["SynthTiny"]["pct"] == round(100 * 7 / 15, 1)
    assert (rows["nuScenesTiny"]["raw"], rows["nuScenesTiny"]["after_geometric"]) == (2, 1)
    tot = res.retention["total"]
    assert (tot["raw"], tot["after_geometric"]) == (17, 8)
    assert tot["rejected_by_rule"]["reader"] == 2 and sum(tot["rejected_by_rule"].values()) == 17 - 8
    assert set(tot["rejected_by_rule"]) == set(RULE_KEYS)


def test_duplicate_ids_across_files_keep_the_first(tmp_path):
    root = tmp_path / "dup"
    px = {1: textured_image(1)}
    a = write_dataset(
        root,
        "A",
        "train",
        [image_record(1, "img/1.png")],
        [flat_annotation(5, 1, tight=SQUARE, proj=SQUARE, trunc=SQUARE)],
        px,
    )
    b = write_dataset(
        root,
        "B",
        "train",
        [image_record(1, "img/1.png")],
        [flat_annotation(5, 1, tight=SQUARE, proj=SQUARE, trunc=SQUARE)],
        px,
    )
    res = filter_files([a, b], root, FilterConfig())
    assert res.kept.column("dataset").to_pylist() == ["A"]
    assert res.rejects.column("reason")[0].as_py().startswith("duplicate ann_id 5")


def test_run_filter_writes_outputs_and_an_empty_glob_is_an_error(tiny_omni3d, tmp_path):
    root = tiny_omni3d["root"]
    cfg = FilterConfig(
        inputs=[str(root / "Omni3D" / "*_train.json"), str(root / "Omni3D" / "*_val.json")], image_root=str(root)
    )
    res = run_filter(
        cfg, tmp_path / "a.parquet", tmp_path / "r.parquet", tmp_path / "m" / "retention.json", progress=False
    )
    assert pq.read_table(tmp_path / "a.parquet").num_rows == res.kept.num_rows == 8
    assert json.loads((tmp_path / "m" / "retention.json").read_text())["total"]["after_geometric"] == 8
    assert "| Total | 17 | 8 | 47.1 |" in (tmp_path / "m" / "retention.md").read_text()
    assert (tmp_path / "m" / "retention.csv").read_text().splitlines()[0].startswith("dataset,raw,after_geometric,pct")
    with pytest.raises(DataError, match="matched no dataset JSON"):
        run_filter(
            FilterConfig(inputs=[str(tmp_path / "nothing*.json")], image_root=str(root)),
            tmp_path / "x.parquet",
            tmp_path / "y.parquet",
            tmp_path / "z.json",
            progress=False,
        )


def test_stage_cli_reads_its_params_section(tiny_omni3d, tmp_path):
    section = yaml.safe_load((REPO / "params.yaml").read_text())["filter"]
    params = {
        "filter": {
            **section,
            "inputs": [str(tiny_omni3d["root"] / "Omni3D" / "*.json")],
            "image_root": str(tiny_omni3d["root"]),
        }
    }
    Params.from_dict(params)  # the repo's filter section, edited, still validates
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "stages.filter",
            "--params",
            str(tmp_path / "params.yaml"),
            "--out",
            str(tmp_path / "ann.parquet"),
            "--rejects",
            str(tmp_path / "rej.parquet"),
            "--metrics",
            str(tmp_path / "ret.json"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    assert "17 annotations -> 8 kept" in out.stdout
    assert pq.read_table(tmp_path / "rej.parquet").num_rows == 17 - 8 + 1  # + the missing image's record


def test_real_kitti_frames_flatten_and_account_for_every_record(kitti_roots, tmp_path):
    from refineany3d.io import kitti_root_to_omni3d, save_omni3d

    root = kitti_roots["pr653"]
    ds = kitti_root_to_omni3d(root, name="KITTI")
    path = save_omni3d(ds, tmp_path / "Omni3D" / "KITTI_train.json")
    res = filter_files([path], root, FilterConfig())
    assert res.kept.num_rows + res.rejects.num_rows == len(ds.annotations)
    assert res.kept.num_rows > 0 and res.retention["total"]["raw"] == len(ds.annotations)
    reasons = {rule_of(r) for r in res.rejects.column("reason").to_pylist()}
    assert "valid3D" in reasons  # DontCare rows
    kept = res.kept.to_pylist()
    assert all(r["footprint_w"] >= 32 and r["footprint_h"] >= 32 and r["visibility"] >= 0.8 for r in kept)


def test_sources_give_each_dataset_its_own_image_root(tiny_omni3d, kitti_roots, tmp_path):
    """A real source beside the synthetic files: one table, each row keeps its own image root,
    records in = kept + rejected per source, and the retention table has a row per dataset."""
    from refineany3d.io import kitti_root_to_omni3d, save_omni3d

    root, kroot = tiny_omni3d["root"], kitti_roots["pr653"]
    ds = kitti_root_to_omni3d(kroot, name="my_kitti")
    kjson = save_omni3d(ds, tmp_path / "my_kitti.json")
    sources = [
        {"dataset": str(root / "Omni3D" / "*_train.json"), "image_root": str(root)},
        {"dataset": str(root / "Omni3D" / "*_val.json"), "image_root": str(root)},
        {"dataset": str(kjson), "image_root": str(kroot)},
    ]
    res = run_filter(
        FilterConfig(),
        tmp_path / "a.parquet",
        tmp_path / "r.parquet",
        tmp_path / "m.json",
        progress=False,
        sources=sources,
    )
    rows = res.kept.to_pylist()
    assert {r["image_root"] for r in rows if r["dataset"] == "my_kitti"} == {str(kroot)}
    assert {r["image_root"] for r in rows if r["dataset"] != "my_kitti"} == {str(root)}
    assert all((Path(r["image_root"]) / r["file_path"]).is_file() for r in rows)
    ret = {d["dataset"]: d for d in res.retention["datasets"]}
    assert ret["my_kitti"]["raw"] == len(ds.annotations)
    assert res.retention["total"]["raw"] == 17 + len(ds.annotations)
    assert res.kept.num_rows + res.rejects.num_rows == res.retention["total"]["raw"] + 1  # + the missing image
    assert {r["split"] for r in rows if r["dataset"] == "my_kitti"} == {"train"}  # KITTI's "training" folder


@pytest.mark.parametrize(
    "info, split",
    [
        ({"split": "train"}, "train"),
        ({"split": "Train"}, "train"),
        ({"split": "training"}, "train"),
        ({"split": "training", "partition": "test"}, "test"),
        ({"split": "Val"}, "val"),
        ({}, ""),
    ],
)
def test_split_names_follow_partition_then_split(info, split):
    from refineany3d.curation.filter import split_name

    assert split_name(info) == split


def test_stage_cli_filters_the_real_training_sources(kitti_roots, tmp_path):
    from refineany3d.io import kitti_root_to_omni3d, save_omni3d

    kroot = kitti_roots["pr653"]
    kjson = save_omni3d(kitti_root_to_omni3d(kroot, name="my_kitti"), tmp_path / "my_kitti.json")
    params = {"real_training": {"sources": [{"dataset": str(kjson), "image_root": str(kroot)}]}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    args = [
        "--params",
        str(tmp_path / "params.yaml"),
        "--sources",
        "real_training",
        "--out",
        str(tmp_path / "a.parquet"),
        "--rejects",
        str(tmp_path / "r.parquet"),
        "--metrics",
        str(tmp_path / "ret.json"),
    ]
    out = subprocess.run(
        [sys.executable, "-m", "stages.filter", *args], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert "1 files" in out.stdout
    assert [d["dataset"] for d in json.loads((tmp_path / "ret.json").read_text())["datasets"]] == ["my_kitti"]

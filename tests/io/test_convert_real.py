"""The real KITTI frames: convert, project every GT box, compare with the labelled 2D boxes,
and round-trip KITTI -> Omni3D -> KITTI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from refineany3d.errors import DataError
from refineany3d.geometry import iou_2d
from refineany3d.io import (
    annotation_box,
    annotation_to_kitti,
    image_cam_offset,
    kitti_results_dir_to_predictions,
    kitti_root_to_omni3d,
    load_omni3d,
    read_label_file,
    save_omni3d,
)
from refineany3d.io.omni3d import check_annotation


@pytest.fixture(scope="module")
def converted(kitti_roots):
    return {name: kitti_root_to_omni3d(root) for name, root in kitti_roots.items()}


def test_twenty_objects_project_onto_their_labelled_boxes(converted):
    ious = []
    for ds in converted.values():
        for ann in ds.annotations:
            if not ann["valid3D"]:
                continue
            tight, trunc = np.array([ann["bbox2D_tight"]]), np.array([ann["bbox2D_trunc"]])
            ious.append(float(iou_2d(trunc, tight)[0, 0]))
    assert len(ious) == 20
    assert min(ious) >= 0.8, ious
    assert 0.95 <= np.mean(ious) <= 0.97  # README: 0.810-0.993, mean 0.960


def test_fields_counts_and_dontcare(converted):
    pr = converted["pr653"]
    assert len(pr.images) == 6
    assert sum(a["valid3D"] for a in pr.annotations) == 10
    dontcare = [a for a in pr.annotations if a["category_name"] == "dontcare"]
    assert len(dontcare) == 15 and all(not a["valid3D"] for a in dontcare)
    im0 = pr.image_by_id()[0]
    assert (im0["width"], im0["height"]) == (1224, 370) and im0["K"][0][0] == pytest.approx(707.0493)
    assert im0["file_path"] == "training/image_2/000000.png"
    ped = next(a for a in pr.annotations if a["image_id"] == 0)
    assert ped["category_name"] == "pedestrian" and ped["category_id"] == 0 and ped["visibility"] == 1.0
    ids = [a["id"] for ds in converted.values() for a in ds.annotations]
    assert len(ids) == len(set(ids))
    known = {im["id"] for im in pr.images}
    for ann in pr.annotations:
        check_annotation(ann, known)  # every written record passes the reader's validation


def test_truncated_car_has_clipped_trunc_box(converted):
    anns = [a for a in converted["mmdet3d"].annotations if a["image_id"] == 8 and a["kitti_truncated"] > 0.8]
    assert len(anns) == 1
    ann = anns[0]
    assert ann["bbox2D_proj"][0] < 0 and ann["bbox2D_trunc"][0] == 0.0 and ann["truncation"] == pytest.approx(0.88)


def test_kitti_omni3d_kitti_roundtrip(converted, kitti_roots, tmp_path):
    for name, ds in converted.items():
        save_omni3d(ds, tmp_path / f"{name}.json")
        back = load_omni3d(tmp_path / f"{name}.json", image_root=kitti_roots[name])
        images = back.image_by_id()
        for image_id, anns in back.annotations_by_image().items():
            stem = images[image_id]["file_path"].split("/")[-1].split(".")[0]
            original = read_label_file(kitti_roots[name] / "training" / "label_2" / f"{stem}.txt")
            rows = [annotation_to_kitti(a, image_cam_offset(images[image_id])).to_line() for a in anns]
            assert rows == [o.to_line() for o in original]


def test_cam_offset_none_shifts_projection(kitti_roots):
    p2 = kitti_root_to_omni3d(kitti_roots["pr653"], cam_offset="p2")
    none = kitti_root_to_omni3d(kitti_roots["pr653"], cam_offset="none")
    a, b = p2.annotations[0], none.annotations[0]
    assert a["center_cam"][0] - b["center_cam"][0] == pytest.approx(p2.images[0]["kitti_cam_offset"][0])
    assert none.images[0]["kitti_cam_offset"] == [0.0, 0.0, 0.0]


def test_pointgnn_results_become_omni3d_predictions(converted, pointgnn_dir):
    preds, other = kitti_results_dir_to_predictions(pointgnn_dir, converted["mmdet3d"], only_dataset_frames=True)
    assert len(preds) == 9 and other == ["000001", "000002", "000004", "000005"]
    assert all(p["category_name"] == "car" and annotation_box({**p, "R_cam": p["pose"]}) for p in preds)
    with pytest.raises(DataError, match="no image with stem"):
        kitti_results_dir_to_predictions(pointgnn_dir, converted["mmdet3d"])


def test_cli_convert_viz_and_to_kitti(kitti_roots, pointgnn_dir, tmp_path):
    root = kitti_roots["mmdet3d"]
    exe = [sys.executable, "-m", "refineany3d.cli"]
    run = lambda *a: subprocess.run(exe + [str(x) for x in a], check=True, capture_output=True, text=True).stdout
    out = run("convert", "kitti", root, "--out", tmp_path / "ds.json")
    assert "2 images, 16 annotations (10 with 3D)" in out
    assert json.loads((tmp_path / "ds.json").read_text())["images"][0]["file_path"].startswith("training/image_2/")
    run(
        "convert",
        "kitti-results",
        pointgnn_dir,
        "--dataset",
        tmp_path / "ds.json",
        "--out",
        tmp_path / "p.json",
        "--only-dataset-frames",
    )
    out = run(
        "viz",
        "--dataset",
        tmp_path / "ds.json",
        "--image-root",
        root,
        "--pred",
        tmp_path / "p.json",
        "--out",
        tmp_path / "viz",
    )
    assert "2 pictures" in out and len(list((tmp_path / "viz").glob("*.png"))) == 2
    run("convert", "to-kitti", "--dataset", tmp_path / "ds.json", "--out", tmp_path / "label_2")
    assert (tmp_path / "label_2" / "000007.txt").read_text() == (root / "training/label_2/000007.txt").read_text()
    run(
        "convert",
        "to-kitti",
        "--dataset",
        tmp_path / "ds.json",
        "--pred",
        tmp_path / "p.json",
        "--out",
        tmp_path / "res",
    )
    rows = read_label_file(tmp_path / "res" / "000008.txt")
    assert len(rows) == 9 and all(r.score is not None for r in rows)


def test_cli_reports_bad_input_cleanly(tmp_path):
    (tmp_path / "bad.json").write_text('{"images": [')
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "refineany3d.cli",
            "viz",
            "--dataset",
            tmp_path / "bad.json",
            "--image-root",
            tmp_path,
            "--out",
            tmp_path / "o",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "bad.json" in r.stderr and "malformed or truncated JSON" in r.stderr

"""Omni3D dataset / results JSON: validation errors name file and record, unknown keys survive."""

import json

import numpy as np
import pytest

from refineany3d.errors import DataError
from refineany3d.geometry import Box3D, rotation_y
from refineany3d.io import load_omni3d, load_results, make_prediction, normalise_file_path, save_omni3d, save_results


def make_dataset(tmp_path, **ann_overrides):
    box = Box3D([1.0, 0.5, 12.0], [1.6, 1.5, 3.9], rotation_y(0.3))
    ann = {
        "id": 7,
        "image_id": 3,
        "category_id": 1,
        "category_name": "car",
        "valid3D": True,
        "behind_camera": False,
        "bbox2D_tight": [10, 20, 60, 70],
        "bbox2D_proj": [9, 19, 61, 71],
        "bbox2D_trunc": [9, 19, 61, 71],
        "truncation": 0.0,
        "visibility": 1.0,
        "lidar_pts": -1,
        "segmentation_pts": -1,
        "depth_error": -1,
        "my_extra_field": {"kept": True},
        **box.to_json(),
    }
    ann.update(ann_overrides)
    data = {
        "info": {"id": 1, "source": "unit", "name": "Unit", "split": "test", "version": "1", "url": ""},
        "images": [
            {
                "id": 3,
                "dataset_id": 1,
                "width": 640,
                "height": 480,
                "file_path": "imgs//a/./b.png",
                "K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
                "src_90_rotate": 0,
                "src_flagged": False,
                "custom_image_key": 5,
            }
        ],
        "categories": [{"id": 1, "name": "car", "supercategory": "vehicle & road"}],
        "annotations": [ann],
        "custom_top_level": [1, 2],
    }
    path = tmp_path / "Unit_test.json"
    path.write_text(json.dumps(data))
    return path


def test_roundtrip_preserves_unknown_keys_and_normalises_paths(tmp_path):
    ds = load_omni3d(make_dataset(tmp_path))
    assert ds.images[0]["file_path"] == "imgs/a/b.png"
    out = tmp_path / "out.json"
    save_omni3d(ds, out)
    back = json.loads(out.read_text())
    assert back["custom_top_level"] == [1, 2]
    assert back["images"][0]["custom_image_key"] == 5
    assert back["annotations"][0]["my_extra_field"] == {"kept": True}
    assert load_omni3d(out).to_json() == ds.to_json()


def test_camera_is_built_per_image(tmp_path):
    ds = load_omni3d(make_dataset(tmp_path))
    cam = ds.camera(ds.images[0])
    assert (cam.width, cam.height, cam.fx) == (640, 480, 500.0)


@pytest.mark.parametrize("fp", ["../outside.png", "a/../../b.png", "/abs/path.png"])
def test_file_path_escaping_the_root_is_an_error(tmp_path, fp):
    with pytest.raises(ValueError):
        normalise_file_path(fp)
    path = make_dataset(tmp_path)
    data = json.loads(path.read_text())
    data["images"][0]["file_path"] = fp
    path.write_text(json.dumps(data))
    with pytest.raises(DataError, match=r"images\[0\] \(id 3\)"):
        load_omni3d(path)


@pytest.mark.parametrize(
    "override, match",
    [
        (dict(dimensions=[1.6, 0.0, 3.9]), "positive"),
        (dict(center_cam=[float("nan"), 0.5, 12.0]), "NaN"),
        (dict(R_cam=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "not a rotation"),
        (dict(bbox3D_cam=[[0, 0, 0]] * 8), "does not match"),
        (dict(bbox2D_tight=[1, 2, 3]), "shape"),
        (dict(image_id=99), "not in images"),
    ],
)
def test_bad_annotation_names_file_and_record(tmp_path, override, match):
    if "center_cam" in override or "dimensions" in override or "R_cam" in override:
        override.setdefault("bbox3D_cam", [[0, 0, 0]] * 8)
    path = make_dataset(tmp_path, **override)
    with pytest.raises(DataError, match=match) as e:
        load_omni3d(path)
    assert "Unit_test.json" in str(e.value) and "annotations[0] (id 7)" in str(e.value)


def test_box_behind_camera_must_be_flagged(tmp_path):
    box = Box3D([0, 0, -4.0], [1, 1, 1], np.eye(3))
    path = make_dataset(tmp_path, **box.to_json())
    with pytest.raises(DataError, match="behind the camera"):
        load_omni3d(path)
    path = make_dataset(tmp_path, behind_camera=True, **box.to_json())
    assert len(load_omni3d(path).annotations) == 1


def test_skip_mode_counts_every_left_out_record(tmp_path):
    path = make_dataset(tmp_path, dimensions=[-1, 1, 1], bbox3D_cam=[[0, 0, 0]] * 8)
    ds = load_omni3d(path, on_error="skip")
    assert ds.annotations == [] and len(ds.skipped) == 1
    assert "positive" in ds.skipped[0].reason and ds.skipped[0].record == "annotations[0] (id 7)"


def test_invalid3d_annotation_needs_no_box(tmp_path):
    path = make_dataset(
        tmp_path,
        valid3D=False,
        dimensions=[-1, -1, -1],
        center_cam=[-1, -1, -1],
        R_cam=[[-1] * 3] * 3,
        bbox3D_cam=[[-1] * 3] * 8,
        category_name="dontcare",
        category_id=2,
    )
    assert len(load_omni3d(path).annotations) == 1


@pytest.mark.parametrize("text", ['{"images": [', '{"images": [], "annotations": [}', ""])
def test_truncated_or_malformed_json(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(DataError, match="malformed or truncated JSON") as e:
        load_omni3d(path)
    assert "bad.json" in str(e.value) and "line" in str(e.value)


def test_missing_file_and_missing_image(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        load_omni3d(tmp_path / "nope.json")
    with pytest.raises(DataError, match="not found under the image root"):
        load_omni3d(make_dataset(tmp_path), image_root=tmp_path)


def test_results_roundtrip_and_validation(tmp_path):
    box = Box3D([1.0, 0.5, 12.0], [1.6, 1.5, 3.9], rotation_y(0.3))
    pred = make_prediction(3, 1, "car", box, 0.9, np.array([10, 20, 60, 70]), extra_key="x")
    assert pred["bbox"] == [10.0, 20.0, 50.0, 50.0]
    save_results([pred], tmp_path / "r.json")
    preds, skipped = load_results(tmp_path / "r.json")
    assert preds == [pred] and skipped == []
    bad = dict(pred, score=float("nan"))
    behind = make_prediction(3, 1, "car", Box3D([0, 0, -3.0], [1, 1, 1], np.eye(3)), 0.5, np.zeros(4))
    (tmp_path / "bad.json").write_text(json.dumps([pred, bad, behind]))
    with pytest.raises(DataError, match=r"prediction\[1\] \(image_id 3\): score"):
        load_results(tmp_path / "bad.json")
    kept, skipped = load_results(tmp_path / "bad.json", on_error="skip")
    assert len(kept) == 1 and len(skipped) == 2 and "behind the camera" in skipped[1].reason

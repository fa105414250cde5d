"""nuScenes camera boxes from the mmdetection3d info file -> Omni3D: every instance kept, each box
where the file's own 2D envelope says it is, and a bad file named in the error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from refineany3d.errors import DataError
from refineany3d.io.mmdet3d import nuscenes_info_to_omni3d

INFO = (
    Path(__file__).resolve().parents[2]
    / ".."
    / "shared"
    / "data"
    / "real"
    / "mmdetection3d"
    / "demo"
    / "data"
    / "nuscenes"
    / "n015-2018-07-24-11-22-45+0800.pkl"
)
needs_info = pytest.mark.skipif(not INFO.is_file(), reason=f"real nuScenes fixture not found: {INFO}")


def iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@needs_info
def test_every_camera_instance_becomes_an_annotation_on_its_own_image():
    import pickle

    raw = pickle.load(open(INFO, "rb"))["data_list"][0]
    ds = nuscenes_info_to_omni3d(INFO)
    assert len(ds.images) == 6 and len(ds.annotations) == sum(len(v) for v in raw["cam_instances"].values()) == 84
    assert all((INFO.parent / im["file_path"]).is_file() and im["width"] == 1600 for im in ds.images)
    assert ds.info["name"] == "nuscenes"  # the filter's nuScenes visibility rule keys on the name
    insts = [i for v in raw["cam_instances"].values() for i in v]
    ious = [iou(a["bbox2D_trunc"], i["bbox"]) for a, i in zip(ds.annotations, insts)]
    assert np.mean(ious) > 0.9 and min(ious) > 0.5  # yaw-only boxes approximate nuScenes' full rotation
    a = ds.annotations[0]
    assert a["bbox2D_tight"] == [-1.0] * 4 and a["truncation"] == -1.0  # nuScenes has no 2D labels
    K = np.asarray(ds.images[0]["K"])
    p = K @ np.asarray(a["center_cam"])
    np.testing.assert_allclose(p[:2] / p[2], insts[0]["center_2d"], atol=1e-3)  # the gravity centre


def test_a_file_that_is_not_an_info_pickle_is_an_error_naming_it(tmp_path):
    bad = tmp_path / "x.pkl"
    bad.write_bytes(b"not a pickle")
    with pytest.raises(DataError, match="x.pkl"):
        nuscenes_info_to_omni3d(bad)

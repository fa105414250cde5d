"""Shared tiny fixtures of the curation tests: small textured images and Omni3D JSONs written
with the io helpers (plus hand-written bad records), so filter -> perturb runs on real formats.

`tiny_omni3d` builds ROOT/Omni3D/{SynthTiny_train,SynthTiny_val,nuScenesTiny_train}.json and
their images under ROOT/images; `TINY_EXPECTED` says which annotations must survive the filter.
Prefect, when a curation test uses it, keeps its state under a throw-away PREFECT_HOME with
analytics off (set here, before any test module imports prefect).
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from refineany3d.categories import category_id
from refineany3d.geometry import Box3D, Camera, projected_envelope, rotation_y, truncated_envelope

if "PREFECT_HOME" not in os.environ:
    os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="refineany3d-prefect-home-")
    atexit.register(shutil.rmtree, os.environ["PREFECT_HOME"], ignore_errors=True)
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90")  # a fresh DB migrates first
os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", tempfile.mkdtemp(prefix="refineany3d-dask-"))

W, H = 640, 480
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
CAMERA = Camera(K, W, H)
UNSET4 = [-1.0, -1.0, -1.0, -1.0]


def textured_image(seed: int, w: int = W, h: int = H) -> np.ndarray:
    """An RGB uint8 (h, w, 3) picture with structure (gradient, blobs, rectangles)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([xx * 255 // max(w - 1, 1), yy * 255 // max(h - 1, 1), (xx + yy) % 256], -1).astype(np.uint8)
    for _ in range(12):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        color = tuple(int(c) for c in rng.integers(0, 255, 3))
        cv2.rectangle(img, (x, y), (x + int(rng.integers(10, 120)), y + int(rng.integers(10, 90))), color, -1)
    return img


def car_box(x: float, z: float, yaw: float = 0.3, dims=(1.8, 1.5, 4.0), y: float = 0.8) -> Box3D:
    return Box3D([x, y, z], list(dims), rotation_y(yaw))


def make_annotation(
    ann_id: int, image_id: int, box: Box3D, camera: Camera = CAMERA, name: str = "car", **overrides
) -> dict:
    """An Omni3D annotation of a box: proj/trunc envelopes from the geometry, tight = trunc."""
    proj, trunc = projected_envelope(box, camera), truncated_envelope(box, camera)
    ann = {
        "id": ann_id,
        "image_id": image_id,
        "category_id": category_id(name),
        "category_name": name,
        "valid3D": True,
        "behind_camera": box.is_behind(),
        "truncation": 0.0,
        "visibility": 1.0,
        "bbox2D_proj": UNSET4 if proj is None else proj.tolist(),
        "bbox2D_trunc": UNSET4 if trunc is None else trunc.tolist(),
        "bbox2D_tight": UNSET4 if trunc is None else trunc.tolist(),
        **box.to_json(),
    }
    ann.update(overrides)
    return ann


def flat_annotation(ann_id: int, image_id: int, tight=None, proj=None, trunc=None, **overrides) -> dict:
    """A valid 3D box well in front plus explicit 2D boxes (for threshold-edge cases)."""
    ann = make_annotation(ann_id, image_id, car_box(0.0, 12.0))
    ann.update(bbox2D_tight=tight or UNSET4, bbox2D_proj=proj or UNSET4, bbox2D_trunc=trunc or UNSET4, **overrides)
    return ann


def image_record(image_id: int, file_path: str, camera: Camera = CAMERA) -> dict:
    return {
        "id": image_id,
        "dataset_id": 0,
        "width": camera.width,
        "height": camera.height,
        "file_path": file_path,
        "K": camera.K.tolist(),
        "src_90_rotate": 0,
        "src_flagged": False,
    }


def write_dataset(
    root: Path,
    name: str,
    split: str,
    images: list[dict],
    annotations: list[dict],
    pixels: dict[int, np.ndarray] | None = None,
) -> Path:
    """Write ROOT/Omni3D/<name>_<split>.json (NaN allowed, to test bad records) and the image PNGs."""
    for im in images:
        if pixels is not None and im["id"] in pixels:
            path = root / im["file_path"]
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), cv2.cvtColor(pixels[im["id"]], cv2.COLOR_RGB2BGR))
    info = {"id": 0, "source": name, "name": name, "split": split, "version": "test", "url": ""}
    cats = sorted({(a["category_id"], a["category_name"]) for a in annotations})
    doc = {
        "info": info,
        "images": images,
        "categories": [{"id": i, "name": n, "supercategory": ""} for i, n in cats],
        "annotations": annotations,
    }
    out = root / "Omni3D" / f"{name}_{split}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc))
    return out


# ann_id -> expected first failing rule ("" = kept) of the tiny dataset.
TINY_EXPECTED = {
    1: "",
    2: "",
    3: "",
    4: "",  # train image 10: four good cars
    5: "footprint",  # far away: tiny
    6: "geom_truncation",  # leaves the image on the right
    7: "visibility",  # visibility 0.5
    8: "reader",  # NaN centre: the reader refuses it
    9: "reader",  # its image file is missing
    10: "valid3D",  # dontcare-like
    11: "",
    12: "",  # train image 11
    13: "iou_tight_proj",  # partly out: tight (= trunc) vs unclipped proj
    21: "",
    22: "truncation",  # val image 20
    31: "",
    32: "visibility",  # nuScenes: visibility 0.7 kept, 0.5 not
}


@pytest.fixture
def tiny_omni3d(tmp_path: Path) -> dict:
    """A tiny Omni3D root (3 dataset files, 5 image records, one of them missing on disk)."""
    return build_tiny_omni3d(tmp_path / "omni3d")


def build_tiny_omni3d(root: Path) -> dict:
    """Write the tiny dataset under root; returns {"root", "files", "expected"}."""
    px = {i: textured_image(i) for i in (10, 11, 20, 30)}
    train_imgs = [
        image_record(10, "images/synth/10.png"),
        image_record(11, "images/synth/11.png"),
        image_record(12, "images/synth/missing.png"),
    ]
    nan_ann = make_annotation(8, 10, car_box(1.0, 14.0))
    nan_ann["center_cam"] = [float("nan"), 0.8, 14.0]
    train_anns = [
        make_annotation(1, 10, car_box(-3.0, 11.0)),
        make_annotation(2, 10, car_box(2.5, 13.0, yaw=1.2)),
        make_annotation(3, 10, car_box(0.0, 8.0, yaw=-0.4)),
        make_annotation(4, 10, car_box(-1.0, 20.0, yaw=2.0)),
        make_annotation(5, 10, car_box(0.0, 90.0)),
        make_annotation(6, 10, car_box(9.0, 10.0)),
        make_annotation(7, 10, car_box(3.0, 16.0), visibility=0.5),
        nan_ann,
        make_annotation(9, 12, car_box(0.0, 12.0)),
        {**make_annotation(10, 10, car_box(0.0, 12.0)), "valid3D": False},
        make_annotation(11, 11, car_box(-2.0, 9.0, dims=(0.6, 1.7, 0.6)), name="pedestrian"),
        make_annotation(12, 11, car_box(2.0, 12.0, yaw=0.9)),
        make_annotation(13, 11, car_box(7.0, 10.0)),
    ]
    files = [
        write_dataset(root, "SynthTiny", "train", train_imgs, train_anns, px),
        write_dataset(
            root,
            "SynthTiny",
            "val",
            [image_record(20, "images/synth/20.png")],
            [make_annotation(21, 20, car_box(1.0, 10.0)), make_annotation(22, 20, car_box(-2.0, 12.0), truncation=0.3)],
            px,
        ),
        write_dataset(
            root,
            "nuScenesTiny",
            "train",
            [image_record(30, "images/nus/30.png")],
            [
                make_annotation(31, 30, car_box(0.5, 11.0), visibility=0.7),
                make_annotation(32, 30, car_box(-2.5, 14.0), visibility=0.5),
            ],
            px,
        ),
    ]
    return {"root": root, "files": files, "expected": TINY_EXPECTED}


@pytest.fixture(scope="session")
def kept_parquet(tmp_path_factory) -> Path:
    """annotations.parquet of the tiny dataset after the filter (8 kept annotations, images on disk)."""
    from refineany3d.config import FilterConfig
    from refineany3d.curation.filter import filter_files, write_parquet

    tmp = tmp_path_factory.mktemp("curation_tiny")
    d = build_tiny_omni3d(tmp / "omni3d")
    return write_parquet(filter_files(d["files"], d["root"], FilterConfig()).kept, tmp / "annotations.parquet")

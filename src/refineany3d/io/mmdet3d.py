"""nuScenes camera boxes from an mmdetection3d info file (info_version 1.1, `cam_instances`) ->
an in-memory Omni3D dataset, for the held-out real check (stage `evaluate_heldout`).

What the file holds, per camera image: `cam2img` (3 x 3 K) and `cam_instances` whose `bbox_3d` is
[x, y, z, l, h, w, yaw] in that camera's frame, (x, y, z) the GRAVITY centre (Omni3D's
center_cam; it projects onto `center_2d`), yaw about the camera's y axis with the KITTI / Omni3D
R_y convention, and `bbox` the clipped envelope of the projected corners. nuScenes has no
hand-drawn 2D boxes, no truncation and no per-camera visibility: like Omni3D's own nuScenes
files, bbox2D_tight stays unset (-1), truncation and visibility are unknown (-1), and the 2D boxes
are the projected / truncated envelopes. A yaw-only box approximates nuScenes' full rotation:
on the project's demo sample the truncated envelope matches `bbox` with mean IoU 0.95.

Read with plain pickle (the files hold only dicts, lists, floats and numpy arrays); the file
is trusted input, as any pickle must be.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
from PIL import Image

from ..categories import categories_json, category_id
from ..errors import DataError, GeometryError
from ..geometry.box import Box3D
from ..geometry.camera import Camera
from ..geometry.project import projected_envelope, truncated_envelope
from .convert import box_or_unset
from .kitti import rotation_y
from .omni3d import Omni3DDataset

NUSCENES_TO_OMNI3D = {
    "car": "car",
    "truck": "truck",
    "trailer": "trailer",
    "bus": "bus",
    "construction_vehicle": "truck",  # Omni3D has no construction-vehicle class
    "bicycle": "bicycle",
    "motorcycle": "motorcycle",
    "pedestrian": "pedestrian",
    "traffic_cone": "traffic cone",
    "barrier": "barrier",
}


def read_info(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            info = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError) as e:
        raise DataError(path, None, f"not a readable mmdetection3d info pickle: {e}") from None
    if not isinstance(info, dict) or "data_list" not in info or "metainfo" not in info:
        raise DataError(path, None, "not an mmdetection3d v2 info file (needs metainfo and data_list)")
    return info


def image_record(root: Path, im: dict, image_id: int, where: str) -> tuple[dict, Camera]:
    path = root / im["img_path"]
    if not path.is_file():
        raise DataError(path, where, "image file not found beside the info file")
    with Image.open(path) as img:
        width, height = img.size
    camera = Camera(np.asarray(im["cam2img"], dtype=np.float64)[:3, :3], width, height)
    rec = {
        "id": image_id,
        "dataset_id": 0,
        "width": width,
        "height": height,
        "file_path": im["img_path"],
        "K": camera.K.tolist(),
        "src_90_rotate": 0,
        "src_flagged": False,
    }
    return rec, camera


def instance_annotation(inst: dict, names: dict[int, str], camera: Camera, where: str) -> dict:
    """One cam_instance -> Omni3D annotation fields (ids are filled in by the caller)."""
    name = NUSCENES_TO_OMNI3D.get(names.get(int(inst["bbox_label_3d"]), ""))
    if name is None:
        raise DataError(where, None, f"unknown nuScenes label {inst['bbox_label_3d']}")
    x, y, z, length, h, w, yaw = (float(v) for v in inst["bbox_3d"])
    try:
        box = Box3D(np.array([x, y, z]), [w, h, length], rotation_y(yaw))
    except GeometryError as e:
        raise DataError(where, None, str(e)) from None
    proj, trunc = projected_envelope(box, camera), truncated_envelope(box, camera)
    return {
        "category_id": category_id(name),
        "category_name": name,
        "bbox2D_tight": box_or_unset(None),
        "bbox2D_proj": box_or_unset(proj),
        "bbox2D_trunc": box_or_unset(trunc),
        "truncation": -1.0,
        "visibility": -1.0,
        "segmentation_pts": -1,
        "lidar_pts": -1,
        "depth_error": -1.0,
        "valid3D": bool(inst.get("bbox_3d_isvalid", True)),
        "behind_camera": box.is_behind(),
        **box.to_json(),
    }


def nuscenes_info_to_omni3d(path: str | Path, name: str = "nuscenes") -> Omni3DDataset:
    """Every camera image of every sample in the info file, file paths relative to its folder."""
    path = Path(path)
    info = read_info(path)
    names = {v: k for k, v in info["metainfo"].get("categories", {}).items()}
    images, anns = [], []
    for s, sample in enumerate(info["data_list"]):
        for cam, insts in sample.get("cam_instances", {}).items():
            image_id = len(images) + 1
            where = f"data_list[{s}].cam_instances.{cam}"
            rec, camera = image_record(path.parent, sample["images"][cam], image_id, where)
            images.append(rec)
            for k, inst in enumerate(insts):
                ann = instance_annotation(inst, names, camera, f"{path}: {where}[{k}]")
                anns.append({**ann, "id": image_id * 1000 + k + 1, "image_id": image_id, "dataset_id": 0})
    if not images:
        raise DataError(path, None, "no cam_instances in the info file")
    meta = {"id": 0, "source": name, "name": name, "split": "test", "version": "mmdet3d-info-1.1", "url": ""}
    cats = categories_json(sorted(set(NUSCENES_TO_OMNI3D.values())))
    return Omni3DDataset(info=meta, images=images, categories=cats, annotations=anns, path=str(path))


__all__ = ["NUSCENES_TO_OMNI3D", "nuscenes_info_to_omni3d"]

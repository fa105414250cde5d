"""KITTI-layout folders <-> Omni3D-format JSON, exactly as spec §4.4.

`kitti_root_to_omni3d(ROOT)` reads ROOT/<split>/{image_2,label_2,calib} and writes one Omni3D
image per label file (file_path relative to ROOT, size read from the image, K = P2[:, :3]) and
one annotation per label row. Field mapping (documented in docs/coordinates.md):

* bbox2D_tight = the label's 2D box; bbox2D_proj / bbox2D_trunc = envelope of the projected
  cuboid, unclipped / clipped to the image; behind_camera = any corner at z <= 0.
* truncation = KITTI `truncated`; visibility from `occluded`: 0 -> 1.0, 1 -> 0.6, 2 -> 0.3,
  3 (unknown) -> -1. lidar_pts, segmentation_pts, depth_error = -1 (unknown).
* DontCare rows are kept as `dontcare` (an Omni3D ignore name) with valid3D false and -1 3D fields.
* The KITTI originals ride along as extra keys (kitti_type, kitti_truncated, kitti_occluded,
  kitti_alpha; kitti_cam_offset on the image) so Omni3D -> KITTI is an exact round trip.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from ..categories import categories_json, category_id
from ..errors import DataError, GeometryError
from ..geometry.box import Box3D
from ..geometry.camera import Camera
from ..geometry.project import projected_envelope, truncated_envelope
from .kitti import (
    DEFAULT_CAM_OFFSET,
    UNSET_DIMS,
    UNSET_LOC,
    UNSET_RY,
    KittiObject,
    box3d_to_kitti_fields,
    check_kitti_object,
    kitti_to_box3d,
    read_calib_file,
    read_label_file,
)
from .omni3d import Omni3DDataset, annotation_box, prediction_box

KITTI_TO_OMNI3D = {
    "Car": "car",
    "Van": "van",
    "Truck": "truck",
    "Pedestrian": "pedestrian",
    "Person_sitting": "person",
    "Cyclist": "cyclist",
    "Tram": "tram",
    "Misc": "misc",
    "DontCare": "dontcare",
}
OMNI3D_TO_KITTI = {v: k for k, v in KITTI_TO_OMNI3D.items()}
OCCLUDED_TO_VISIBILITY = {0: 1.0, 1: 0.6, 2: 0.3, 3: -1.0}
IMAGE_EXTS = (".png", ".jpg", ".jpeg")
UNSET3 = [-1.0, -1.0, -1.0]


def kitti_root_to_omni3d(
    root: str | Path,
    split: str = "training",
    cam_offset: str = DEFAULT_CAM_OFFSET,
    dataset_id: int = 0,
    name: str = "KITTI",
    image_id_offset: int = 0,
) -> Omni3DDataset:
    """Convert a KITTI-layout folder into an in-memory Omni3D dataset (see module docstring)."""
    root = Path(root)
    label_dir = root / split / "label_2"
    if not label_dir.is_dir():
        raise DataError(label_dir, None, "no label_2 folder (expected ROOT/<split>/{image_2,label_2,calib})")
    images, anns = [], []
    for label_path in sorted(label_dir.glob("*.txt")):
        image, frame_anns = convert_frame(root, split, label_path.stem, cam_offset, dataset_id, image_id_offset)
        images.append(image)
        anns.extend(frame_anns)
    if not images:
        raise DataError(label_dir, None, "no label files")
    names = [KITTI_TO_OMNI3D[t] for t in KITTI_TO_OMNI3D]
    info = {
        "id": dataset_id,
        "source": name,
        "name": name,
        "split": split,
        "version": "kitti-convert-1",
        "url": "",
        "kitti_cam_offset_mode": cam_offset,
    }
    return Omni3DDataset(info=info, images=images, categories=categories_json(names), annotations=anns, path=str(root))


def frame_subset(ds: Omni3DDataset, first: str, last: str, part: str) -> Omni3DDataset:
    """The frames of a converted KITTI root whose id (file stem) lies in [first, last], with their
    annotations: a fixed, id-based part of the root (params kitti.partitions)."""
    images = [im for im in ds.images if first <= Path(im["file_path"]).stem <= last]
    ids = {int(im["id"]) for im in images}
    if not images:
        raise DataError(ds.path, None, f"partition {part!r}: no frame id in [{first}, {last}]")
    info = dict(ds.info, partition=part, frames=[first, last])
    return Omni3DDataset(
        info, images, ds.categories, [a for a in ds.annotations if int(a["image_id"]) in ids], dict(ds.extra)
    )


def find_image(root: Path, split: str, stem: str) -> Path:
    for ext in IMAGE_EXTS:
        p = root / split / "image_2" / f"{stem}{ext}"
        if p.is_file():
            return p
    raise DataError(root / split / "image_2" / f"{stem}.png", f"frame {stem}", "image not found for this label file")


def label_path_of(root: Path, split: str, stem: str) -> Path:
    return root / split / "label_2" / f"{stem}.txt"


def image_size(path: Path, record: str) -> tuple[int, int]:
    """(width, height) from the image file's header; a file that is not an image (a text file
    named .png, an empty file) raises a DataError naming it."""
    try:
        with Image.open(path) as im:
            return im.size
    except (OSError, ValueError) as e:  # PIL.UnidentifiedImageError is an OSError
        raise DataError(path, record, f"not a readable image ({type(e).__name__})") from None


def convert_frame(
    root: Path, split: str, stem: str, cam_offset: str, dataset_id: int, image_id_offset: int
) -> tuple[dict, list[dict]]:
    """The image record and the annotations of one KITTI frame."""
    image_path = find_image(root, split, stem)
    calib_path = root / split / "calib" / f"{stem}.txt"
    if not calib_path.is_file():
        raise DataError(calib_path, f"frame {stem}", "calib file not found for this label file")
    calib = read_calib_file(calib_path)
    width, height = image_size(image_path, f"frame {stem}")
    try:
        camera = Camera(calib.K, width, height)
        delta = calib.cam_offset(cam_offset)
    except GeometryError as e:
        raise DataError(calib_path, "P2", f"P2[:, :3] is not a camera matrix: {e}") from None
    except np.linalg.LinAlgError:
        raise DataError(calib_path, "P2", "P2[:, :3] is singular (not a camera matrix)") from None
    if not stem.isdigit():
        raise DataError(
            label_path_of(root, split, stem),
            f"frame {stem}",
            "KITTI frames are named by number (NNNNNN.txt): the image id is the number",
        )
    image_id = image_id_offset + int(stem)
    image = {
        "id": image_id,
        "dataset_id": dataset_id,
        "width": width,
        "height": height,
        "file_path": image_path.relative_to(root).as_posix(),
        "K": camera.K.tolist(),
        "src_90_rotate": 0,
        "src_flagged": False,
        "kitti_cam_offset": delta.tolist(),
    }
    label_path = root / split / "label_2" / f"{stem}.txt"
    anns = []
    for row, obj in enumerate(read_label_file(label_path)):
        check_kitti_object(obj, label_path, row + 1)
        ann = kitti_object_to_annotation(obj, camera, delta, label_path, row)
        ann.update(
            id=image_id * 1000 + row + 1, image_id=image_id, dataset_id=dataset_id
        )  # never 0: COCO-style evaluators treat id 0 as "unmatched"
        anns.append(ann)
    return image, anns


def kitti_object_to_annotation(obj: KittiObject, camera: Camera, delta: np.ndarray, path: Path, row: int) -> dict:
    """Omni3D annotation fields of one KITTI row (ids are filled in by the caller)."""
    name = KITTI_TO_OMNI3D.get(obj.type)
    if name is None:
        raise DataError(path, f"line {row + 1}", f"unknown KITTI type {obj.type!r}")
    ann = {
        "category_id": category_id(name),
        "category_name": name,
        "bbox2D_tight": [float(v) for v in obj.bbox],
        "truncation": float(obj.truncated),
        "visibility": OCCLUDED_TO_VISIBILITY.get(obj.occluded, -1.0),
        "segmentation_pts": -1,
        "lidar_pts": -1,
        "depth_error": -1.0,
        "kitti_type": obj.type,
        "kitti_truncated": obj.truncated,
        "kitti_occluded": obj.occluded,
        "kitti_alpha": obj.alpha,
    }
    if obj.is_dontcare:
        ann.update(
            valid3D=False,
            behind_camera=False,
            bbox2D_proj=[-1.0] * 4,
            bbox2D_trunc=[-1.0] * 4,
            center_cam=UNSET3,
            dimensions=UNSET3,
            R_cam=[UNSET3] * 3,
            bbox3D_cam=[UNSET3] * 8,
        )
        return ann
    try:
        box = kitti_to_box3d(obj, delta)
    except GeometryError as e:
        raise DataError(path, f"line {row + 1} ({obj.type})", str(e)) from None
    proj, trunc = projected_envelope(box, camera), truncated_envelope(box, camera)
    ann.update(
        valid3D=True,
        behind_camera=box.is_behind(),
        **box.to_json(),
        bbox2D_proj=box_or_unset(proj),
        bbox2D_trunc=box_or_unset(trunc),
    )
    return ann


def box_or_unset(b: np.ndarray | None) -> list[float]:
    return [-1.0] * 4 if b is None else [float(v) for v in b]


# ---------------------------------------------------------------- Omni3D -> KITTI


def annotation_to_kitti(ann: dict, delta: np.ndarray) -> KittiObject:
    """The KITTI row of an Omni3D annotation (exact inverse of kitti_object_to_annotation)."""
    ktype = ann.get("kitti_type") or OMNI3D_TO_KITTI.get(ann["category_name"], ann["category_name"])
    trunc = float(ann.get("kitti_truncated", max(ann.get("truncation", 0.0), 0.0)))
    occ = int(ann.get("kitti_occluded", visibility_to_occluded(ann.get("visibility", -1.0))))
    box = annotation_box(ann)
    if box is None:
        return KittiObject(
            ktype,
            trunc,
            occ,
            float(ann.get("kitti_alpha", UNSET_RY)),
            tuple(ann["bbox2D_tight"]),
            UNSET_DIMS,
            UNSET_LOC,
            UNSET_RY,
        )
    hwl, loc, ry, alpha = box3d_to_kitti_fields(box, delta)
    alpha = float(ann.get("kitti_alpha", alpha))  # the labelled alpha, when the row came from KITTI
    bbox = ann["bbox2D_tight"] if ann.get("bbox2D_tight", [-1])[0] != -1 else ann["bbox2D_trunc"]
    return KittiObject(ktype, trunc, occ, alpha, tuple(bbox), hwl, loc, ry)


def visibility_to_occluded(v: float) -> int:
    if v < 0:
        return 3
    return 0 if v >= 0.8 else (1 if v >= 0.45 else 2)


def image_cam_offset(image: dict) -> np.ndarray:
    """The camera-2 offset recorded at conversion time (zeros for non-KITTI sources)."""
    return np.asarray(image.get("kitti_cam_offset", [0.0, 0.0, 0.0]), dtype=np.float64)


def prediction_to_kitti(pred: dict, camera: Camera, delta: np.ndarray, kitti_type: str) -> KittiObject:
    """KITTI result row of a prediction: 2D box = projected cuboid clipped to the image (spec §4.4)."""
    box = prediction_box(pred)
    hwl, loc, ry, alpha = box3d_to_kitti_fields(box, delta)
    trunc = truncated_envelope(box, camera)
    bbox = tuple(trunc.tolist()) if trunc is not None else (0.0, 0.0, 0.0, 0.0)
    return KittiObject(kitti_type, -1.0, -1, alpha, bbox, hwl, loc, ry, score=float(pred["score"]))


def kitti_result_to_prediction(obj: KittiObject, image: dict, delta: np.ndarray) -> dict:
    """An Omni3D results record of a KITTI result row (bbox from the row, XYWH)."""
    from .omni3d import make_prediction

    box: Box3D = kitti_to_box3d(obj, delta)
    name = KITTI_TO_OMNI3D.get(obj.type, obj.type.lower())
    x1, y1, x2, y2 = obj.bbox
    score = 1.0 if obj.score is None else obj.score
    return make_prediction(
        image["id"], category_id(name), name, box, score, np.array([x1, y1, x2, y2]), kitti_type=obj.type
    )


def result_files(result_dir: str | Path) -> list[Path]:
    """The NNNNNN.txt files of a KITTI result folder; a missing folder, a file, or a folder
    without any .txt is a DataError (a mistyped path must not read as "no detections")."""
    result_dir = Path(result_dir)
    if not result_dir.exists():
        raise DataError(result_dir, None, "result folder not found")
    if not result_dir.is_dir():
        raise DataError(result_dir, None, "not a folder (a KITTI result folder holds one NNNNNN.txt per frame)")
    files = sorted(result_dir.glob("*.txt"))
    if not files:
        raise DataError(result_dir, None, "no KITTI result files (*.txt)")
    return files


def result_row_prediction(obj: KittiObject, image: dict, path: Path, lineno: int) -> dict:
    """The prediction of one non-DontCare result row, with the checks every reader applies:
    positive sizes, and a box centre in front of the camera (z > 0)."""
    check_kitti_object(obj, path, lineno)
    try:
        p = kitti_result_to_prediction(obj, image, image_cam_offset(image))
    except ValueError as e:  # GeometryError
        raise DataError(path, f"line {lineno} ({obj.type})", str(e)) from None
    if p["center_cam"][2] <= 0:
        raise DataError(
            path, f"line {lineno} ({obj.type})", f"box centre is behind the camera (z = {p['center_cam'][2]:.3f})"
        )
    return p


def kitti_results_dir_to_predictions(
    result_dir: str | Path, ds: Omni3DDataset, only_dataset_frames: bool = False
) -> tuple[list[dict], list[str]]:
    """Read a KITTI result folder (NNNNNN.txt per frame) against a converted dataset's images.

    A result file whose frame is not in the dataset is an error, or, with only_dataset_frames,
    left out and returned in the second list so the caller reports it. A DontCare row is not a
    prediction: an error naming file and line.
    """
    from .omni3d import images_by_stem

    by_stem = images_by_stem(ds)
    preds, other_frames = [], []
    for path in result_files(result_dir):
        image = by_stem.get(path.stem)
        if image is None:
            if not only_dataset_frames:
                raise DataError(path, None, f"no image with stem {path.stem!r} in the dataset {ds.path}")
            other_frames.append(path.stem)
            continue
        for i, obj in enumerate(read_label_file(path)):
            if obj.is_dontcare:
                raise DataError(
                    path,
                    f"line {i + 1} (DontCare)",
                    "a DontCare row is not a prediction; " "result files hold detections only",
                )
            preds.append(result_row_prediction(obj, image, path, i + 1))
    return preds, other_frames


__all__ = [
    "KITTI_TO_OMNI3D",
    "frame_subset",
    "OCCLUDED_TO_VISIBILITY",
    "annotation_to_kitti",
    "image_cam_offset",
    "kitti_object_to_annotation",
    "kitti_result_to_prediction",
    "kitti_results_dir_to_predictions",
    "result_files",
    "result_row_prediction",
    "kitti_root_to_omni3d",
    "prediction_to_kitti",
    "visibility_to_occluded",
]

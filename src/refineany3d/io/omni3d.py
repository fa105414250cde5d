"""Omni3D dataset JSON (spec §1) and Omni3D results JSON (spec §2.1): read, validate, write.

Records stay plain dicts, so keys this code does not know survive a read/write round trip;
typed views (`Camera`, `Box3D`) are built on demand. Validation errors name the file and the
record (`images[3] (id 17)`). With `on_error="skip"` a bad record is left out *and counted*
in `dataset.skipped` (record, reason), which callers must report; nothing is dropped silently.
"""

from __future__ import annotations

import json
import math
import posixpath
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..geometry.box import ROTATION_ATOL, Box3D, cuboid_corners
from ..geometry.camera import Camera, check_intrinsics
from .atomic import atomic_write_json

TOP_KEYS = ("info", "images", "categories", "annotations")
UNSET_BOX2D = [-1.0, -1.0, -1.0, -1.0]
CORNER_ATOL = 1e-2  # metres: bbox3D_cam must match center/dims/R to this


@dataclass
class Skipped:
    """A record left out under on_error='skip', with where it was and why."""

    path: str
    record: str
    reason: str


@dataclass
class Omni3DDataset:
    """One dataset JSON file: COCO-like info / images / categories / annotations."""

    info: dict
    images: list[dict]
    categories: list[dict]
    annotations: list[dict]
    extra: dict = field(default_factory=dict)
    path: str = "<memory>"
    skipped: list[Skipped] = field(default_factory=list)

    def camera(self, image: dict) -> Camera:
        """The image's own camera (K, width, height): built per image, never shared."""
        return Camera(np.asarray(image["K"], dtype=np.float64), int(image["width"]), int(image["height"]))

    def image_by_id(self) -> dict[int, dict]:
        return {int(im["id"]): im for im in self.images}

    def annotations_by_image(self) -> dict[int, list[dict]]:
        out: dict[int, list[dict]] = {int(im["id"]): [] for im in self.images}
        for ann in self.annotations:
            out.setdefault(int(ann["image_id"]), []).append(ann)
        return out

    def to_json(self) -> dict:
        return {
            "info": self.info,
            "images": self.images,
            "categories": self.categories,
            "annotations": self.annotations,
            **self.extra,
        }


def annotation_box(ann: dict) -> Box3D | None:
    """The annotation's Box3D, or None when it has no valid 3D box (valid3D false)."""
    if not ann.get("valid3D", True):
        return None
    return Box3D(ann["center_cam"], ann["dimensions"], ann["R_cam"])


def normalise_file_path(file_path: str) -> str:
    """Collapse `//`, `./` and `a/../` in a root-relative path; an absolute path or one that
    escapes the image root raises ValueError."""
    if not isinstance(file_path, str) or not file_path:
        raise ValueError(f"file_path must be a non-empty string, got {file_path!r}")
    fp = file_path.replace("\\", "/")
    if fp.startswith("/") or (len(fp) > 1 and fp[1] == ":"):
        raise ValueError(f"file_path {file_path!r} is absolute; it must be relative to the image root")
    norm = posixpath.normpath(fp)
    if norm == ".." or norm.startswith("../") or norm == ".":
        raise ValueError(f"file_path {file_path!r} escapes the image root")
    return norm


def read_json(path: str | Path) -> Any:
    """json.load with a DataError naming the file, line and column on malformed/truncated input."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(path, None, "file not found") from None
    except IsADirectoryError:
        raise DataError(path, None, "is a folder, not a JSON file") from None
    except UnicodeDecodeError as e:
        raise DataError(path, f"byte {e.start}", "not a UTF-8 text file (a binary file given as JSON?)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise DataError(path, f"line {e.lineno} column {e.colno}", f"malformed or truncated JSON: {e.msg}") from None


def load_omni3d(path: str | Path, image_root: str | Path | None = None, on_error: str = "raise") -> Omni3DDataset:
    """Read and validate a dataset JSON. With image_root, every image file must exist under it."""
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    raw = read_json(path)
    if not isinstance(raw, dict) or any(k not in raw for k in ("images", "annotations")):
        raise DataError(path, None, "not an Omni3D dataset JSON (needs 'images' and 'annotations')")
    info = raw.get("info", {})
    info = info[0] if isinstance(info, list) and info else info
    ds = Omni3DDataset(
        info=info,
        images=[],
        categories=list(raw.get("categories", [])),
        annotations=[],
        extra={k: v for k, v in raw.items() if k not in TOP_KEYS},
        path=str(path),
    )
    if not isinstance(raw["images"], list) or not isinstance(raw["annotations"], list):
        raise DataError(path, None, "'images' and 'annotations' must be lists")
    image_seen: dict[int, int] = {}
    ds.images = _keep_valid(
        ds,
        raw["images"],
        "images",
        lambda r, i: (check_image(r, image_root), unique_id(r["id"], i, image_seen, "images")),
        on_error,
    )
    known = {int(im["id"]) for im in ds.images}
    fast_ok = batch_valid_3d(raw["annotations"])
    ann_seen: dict[int, int] = {}
    ds.annotations = _keep_valid(
        ds,
        raw["annotations"],
        "annotations",
        lambda r, i: (
            check_annotation(r, known, skip_3d=id(r) in fast_ok),
            unique_id(r["id"], i, ann_seen, "annotations") if "id" in r else None,
        ),
        on_error,
    )
    return ds


def as_id(value: Any, name: str = "id") -> int:
    """An integer id (an int, or a float with an integral value); a string, bool or fraction raises."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


def unique_id(value: Any, index: int, seen: dict[int, int], kind: str) -> None:
    """Record an id; a second record with the same id raises, naming the first."""
    key = as_id(value)
    if key in seen:
        raise ValueError(f"duplicate id {key} (also {kind}[{seen[key]}]): each record needs its own id")
    seen[key] = index


def images_by_stem(ds: Omni3DDataset) -> dict[str, dict]:
    """{file stem: image}, for readers and writers that match KITTI files (NNNNNN.txt) to images
    by stem; two images with the same stem raise a DataError naming both (one file would
    silently take the other's rows)."""
    out: dict[str, dict] = {}
    where: dict[str, int] = {}
    for i, im in enumerate(ds.images):
        stem = Path(im["file_path"]).stem
        if stem in out:
            j = where[stem]
            raise DataError(
                ds.path,
                f"images[{i}] (id {im['id']})",
                f"file stem {stem!r} is also the stem of images[{j}] (id {out[stem]['id']}, "
                f"{out[stem]['file_path']}); KITTI files are named by stem, so each image needs its own",
            )
        out[stem], where[stem] = im, i
    return out


def batch_valid_3d(
    records: list,
    rot_keys: tuple[str, ...] = ("R_cam",),
    corners_key: str = "bbox3D_cam",
    behind_key: str | None = "behind_camera",
) -> set[int]:
    """ids (Python object ids) of the valid3D records whose 3D box passes every check, found
    vectorised over all records at once. The rest are checked one by one by check_annotation,
    which also writes the error message; the two paths apply the same rules."""
    recs = [r for r in records if isinstance(r, dict) and r.get("valid3D", True)]
    try:
        c = np.asarray([r["center_cam"] for r in recs], dtype=np.float64).reshape(-1, 3)  # (N, 3)
        d = np.asarray([r["dimensions"] for r in recs], dtype=np.float64).reshape(-1, 3)  # (N, 3)
        R = np.asarray([_first_key(r, rot_keys) for r in recs], dtype=np.float64).reshape(-1, 3, 3)  # (N, 3, 3)
        has = np.array([corners_key in r for r in recs], dtype=bool)
        v = np.asarray([r.get(corners_key, [[0.0] * 3] * 8) for r in recs], dtype=np.float64).reshape(-1, 8, 3)
    except (KeyError, TypeError, ValueError):
        return set()  # ragged or missing fields: let the per-record path name them
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(c).all(1) & np.isfinite(d).all(1) & (d > 0).all(1) & np.isfinite(R).all((1, 2))
        ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max((1, 2)) <= ROTATION_ATOL
        ok &= ortho & (np.linalg.det(np.where(ok[:, None, None], R, np.eye(3))) > 0)
        corners = cuboid_corners(c, np.where(ok[:, None], d, 1.0), np.where(ok[:, None, None], R, np.eye(3)))
        ok &= ~has | (np.isfinite(v).all((1, 2)) & (np.abs(corners - v).max((1, 2)) <= CORNER_ATOL))
    flagged = np.array([bool(behind_key and r.get(behind_key, False)) for r in recs], dtype=bool)
    ok &= (c[:, 2] > 0) | flagged
    return {id(r) for r, good in zip(recs, ok) if good}


def _first_key(rec: dict, keys: tuple[str, ...]):
    for k in keys:
        if k in rec:
            return rec[k]
    raise KeyError(keys[0])


def _keep_valid(ds: Omni3DDataset, records: Iterable[dict], kind: str, check, on_error: str) -> list[dict]:
    kept = []
    for i, rec in enumerate(records):
        where = f"{kind}[{i}] (id {rec.get('id') if isinstance(rec, dict) else '?'})"
        try:
            if not isinstance(rec, dict):
                raise ValueError(f"expected an object, got {type(rec).__name__}")
            check(rec, i)
        except (ValueError, KeyError, TypeError) as e:
            reason = f"missing key {e}" if isinstance(e, KeyError) else str(e)
            if on_error == "raise":
                raise DataError(ds.path, where, reason) from None
            ds.skipped.append(Skipped(ds.path, where, reason))
            continue
        kept.append(rec)
    return kept


def check_image(img: dict, image_root: str | Path | None) -> None:
    """Validate (and normalise file_path of) one image record in place."""
    as_id(img["id"])
    check_intrinsics(np.asarray(img["K"], dtype=np.float64), img["width"], img["height"])
    img["file_path"] = normalise_file_path(img["file_path"])
    if image_root is not None and not (Path(image_root) / img["file_path"]).is_file():
        raise ValueError(f"image file {img['file_path']!r} not found under the image root")


def check_annotation(ann: dict, image_ids: set[int], skip_3d: bool = False) -> None:
    """Validate one annotation: ids, 2D boxes, and (when valid3D) a consistent 3D box in front.
    skip_3d: the 3D part was already checked vectorised (batch_valid_3d)."""
    if as_id(ann["image_id"], "image_id") not in image_ids:
        raise ValueError(f"image_id {ann['image_id']} is not in images")
    int(ann["category_id"]), str(ann["category_name"])
    for key in ("bbox2D_tight", "bbox2D_proj", "bbox2D_trunc"):
        if key in ann:
            check_finite(ann[key], key, (4,))
    if not ann.get("valid3D", True) or skip_3d:
        return
    box = annotation_box(ann)
    if "bbox3D_cam" in ann:
        corners = check_finite(ann["bbox3D_cam"], "bbox3D_cam", (8, 3))
        if not np.allclose(corners, box.corners(), atol=CORNER_ATOL):
            raise ValueError("bbox3D_cam does not match center_cam/dimensions/R_cam (corner order?)")
    if box.depth <= 0 and not ann.get("behind_camera", False):
        raise ValueError(f"box centre is behind the camera (z = {box.depth:.3f}) but behind_camera is false")


def check_finite(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    if (
        len(shape) == 1
        and isinstance(value, list)
        and len(value) == shape[0]
        and all(isinstance(v, int | float) and math.isfinite(v) for v in value)
    ):
        return value  # fast path for the common plain-list case
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has NaN/inf: {arr.tolist()}")
    return arr


def save_omni3d(ds: Omni3DDataset, path: str | Path) -> Path:
    """Write the dataset JSON atomically (unknown keys included)."""
    return atomic_write_json(path, ds.to_json())


# ---------------------------------------------------------------- results (predictions) JSON


def load_results(path: str | Path, on_error: str = "raise") -> tuple[list[dict], list[Skipped]]:
    """Read an Omni3D results JSON (a list of per-instance predictions) and validate each one."""
    raw = read_json(path)
    if not isinstance(raw, list):
        raise DataError(path, None, "an Omni3D results JSON is a list of predictions")
    kept, skipped = [], []
    fast_ok = batch_valid_3d(raw, rot_keys=("pose", "R_cam"), corners_key="bbox3D", behind_key=None)
    for i, pred in enumerate(raw):
        where = f"prediction[{i}] (image_id {pred.get('image_id') if isinstance(pred, dict) else '?'})"
        try:
            if not isinstance(pred, dict):
                raise ValueError(f"expected an object, got {type(pred).__name__}")
            check_prediction(pred, skip_3d=id(pred) in fast_ok)
        except (ValueError, KeyError, TypeError) as e:
            reason = f"missing key {e}" if isinstance(e, KeyError) else str(e)
            if on_error == "raise":
                raise DataError(path, where, reason) from None
            skipped.append(Skipped(str(path), where, reason))
            continue
        kept.append(pred)
    return kept, skipped


def check_prediction(pred: dict, skip_3d: bool = False) -> None:
    """Validate one prediction; skip_3d: its 3D box was already checked by batch_valid_3d."""
    as_id(pred["image_id"], "image_id"), as_id(pred["category_id"], "category_id")
    score = float(pred["score"])
    if not math.isfinite(score):
        raise ValueError(f"score is not finite: {score}")
    check_finite(pred["bbox"], "bbox", (4,))
    if skip_3d:
        return
    box = prediction_box(pred)
    if box.depth <= 0:
        raise ValueError(f"predicted box centre is behind the camera (z = {box.depth:.3f})")


def prediction_box(pred: dict) -> Box3D:
    """Box3D of a prediction; the rotation is `pose` (Cube R-CNN) or `R_cam`."""
    R = pred.get("pose", pred.get("R_cam"))
    if R is None:
        raise KeyError("'pose'")
    return Box3D(pred["center_cam"], pred["dimensions"], R)


def make_prediction(
    image_id: int, category_id: int, category_name: str, box: Box3D, score: float, bbox_xyxy: np.ndarray, **extra: Any
) -> dict:
    """One results-format record; bbox is written as XYWH as Omni3D's evaluator expects."""
    x1, y1, x2, y2 = (float(v) for v in bbox_xyxy)
    return {
        "image_id": int(image_id),
        "category_id": int(category_id),
        "category_name": category_name,
        "bbox": [x1, y1, x2 - x1, y2 - y1],
        "score": float(score),
        "bbox3D": box.corners().tolist(),
        "center_cam": box.center.tolist(),
        "dimensions": box.dims.tolist(),
        "pose": box.R.tolist(),
        "depth": box.depth,
        **extra,
    }


def save_results(preds: list[dict], path: str | Path) -> Path:
    return atomic_write_json(path, preds)


__all__ = [
    "Omni3DDataset",
    "Skipped",
    "annotation_box",
    "as_id",
    "check_annotation",
    "check_image",
    "images_by_stem",
    "load_omni3d",
    "load_results",
    "make_prediction",
    "normalise_file_path",
    "prediction_box",
    "read_json",
    "save_omni3d",
    "save_results",
]

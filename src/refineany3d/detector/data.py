"""The detector's objects: one row per (image, 2D box), with its crop, geometric features and,
for labelled data, its 3D targets.

    table = read_objects([Path("data/omni3d/Omni3D/SynthStreet_train.json"), ...], "data/omni3d", cfg)

Where the 2D boxes come from:
* labelled / GT mode: each annotation's own 2D box (`cfg.box2d_field`: tight -> bbox2D_tight,
  trunc -> bbox2D_trunc, proj -> bbox2D_proj; no fallback: an unset tight box marks an object
  nobody can see, which gets no row) - the training labels, or the paper's "w/ GT 2D box"
  oracle setting at test time (real Omni3D files without tight boxes: use trunc);
* detections mode: an Omni3D results JSON of 2D detections (`bbox` XYWH, category_name, score).

Each crop is cut ONCE per object with the shared `refineany3d.render` crop function, at a larger
"cache" margin, so training can jitter the 2D box (shift / scale) by re-warping the cached crop
instead of re-reading the image. Rows that cannot be used (no usable 2D box, box smaller than
`min_box_px`, truncation above `max_truncation` when training, no 3D box) are counted in
`rejects` with the reason; records in = rows + rejects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..geometry.box import Box3D
from ..imagefile import read_rgb
from ..io.omni3d import Omni3DDataset, annotation_box, load_omni3d, load_results
from ..render import CropTransform, crop_image

BOX_FIELDS = {"tight": "bbox2D_tight", "trunc": "bbox2D_trunc", "proj": "bbox2D_proj"}
CACHE_FACTOR = 1.25  # cached crop: margin and side x this, room for the box jitter
N_GEOM = 10


@dataclass
class ObjectTable:
    """N objects: cached crops and everything needed to build features / targets / predictions."""

    crops: np.ndarray  # (N, Sc, Sc, 3) uint8 RGB, cached crop
    cache: np.ndarray  # (N, 3) cached CropTransform (x0, y0, scale)
    box2d: np.ndarray  # (N, 4) xyxy image pixels
    K: np.ndarray  # (N, 3, 3)
    image_size: np.ndarray  # (N, 2) width, height
    category: list[str]
    image_id: np.ndarray  # (N,) int64
    ann_id: np.ndarray  # (N,) int64, -1 for detections
    score2d: np.ndarray  # (N,) 2D detection score (1 for GT boxes)
    source: list[str]  # the dataset file of each row
    boxes: list[Box3D | None] = field(default_factory=list)  # GT box per row (labelled mode)
    rejects: list[dict] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.image_id)

    def subset(self, idx: np.ndarray) -> ObjectTable:
        idx = np.asarray(idx, dtype=np.int64)
        pick = lambda seq: [seq[i] for i in idx]  # noqa: E731
        return ObjectTable(
            self.crops[idx],
            self.cache[idx],
            self.box2d[idx],
            self.K[idx],
            self.image_size[idx],
            pick(self.category),
            self.image_id[idx],
            self.ann_id[idx],
            self.score2d[idx],
            pick(self.source),
            pick(self.boxes) if self.boxes else [],
            list(self.rejects),
        )


def cache_size(crop_size: int) -> int:
    return int(round(crop_size * CACHE_FACTOR))


def annotation_box2d(ann: dict, mode: str) -> np.ndarray | None:
    """The annotation's 2D box (xyxy) of field `mode` (no fallback: an unset tight box means the
    object is not visible, and a 2D labeler would not have boxed it); None when unset."""
    b = ann.get(BOX_FIELDS[mode])
    if b is not None and list(b) != [-1, -1, -1, -1] and np.all(np.isfinite(b)):
        return np.asarray(b, dtype=np.float64)
    return None


def geometric_features(box2d: np.ndarray, K: np.ndarray, image_size: np.ndarray) -> np.ndarray:
    """(N, 10) float32: box centre relative to the principal point and box size, both divided by
    the focal length; log of box size / focal; log focal; whether the box touches the left /
    right / top-or-bottom image border (a truncation cue)."""
    b = np.asarray(box2d, dtype=np.float64).reshape(-1, 4)
    f = K[:, [0, 1], [0, 1]]  # (N, 2) fx, fy
    c = K[:, [0, 1], [2, 2]]  # (N, 2) cx, cy
    ctr, size = (b[:, :2] + b[:, 2:]) / 2.0, np.maximum(b[:, 2:] - b[:, :2], 1.0)
    wh = np.asarray(image_size, dtype=np.float64).reshape(-1, 2)
    touch = np.stack(
        [b[:, 0] <= 1.0, b[:, 2] >= wh[:, 0] - 2.0, (b[:, 1] <= 1.0) | (b[:, 3] >= wh[:, 1] - 2.0)], axis=1
    ).astype(np.float64)
    feats = np.concatenate(
        [(ctr - c) / f, size / f * 4.0, np.log(size / f) / 3.0, np.log(f[:, :1] / 500.0), touch], axis=1
    )  # (N, 2 + 2 + 2 + 1 + 3)
    return feats.astype(np.float32)


def jitter_box(box2d: np.ndarray, rng: np.random.Generator, amount: float, image_size: np.ndarray) -> np.ndarray:
    """Shift each box by U(-a, a) x its size and scale its sides by exp(U(-a, a)), clipped to the image."""
    b = np.asarray(box2d, dtype=np.float64).reshape(-1, 4)
    ctr, size = (b[:, :2] + b[:, 2:]) / 2.0, b[:, 2:] - b[:, :2]
    ctr = ctr + rng.uniform(-amount, amount, size=ctr.shape) * size
    size = size * np.exp(rng.uniform(-amount, amount, size=size.shape))
    out = np.concatenate([ctr - size / 2, ctr + size / 2], axis=1)
    wh = np.asarray(image_size, dtype=np.float64).reshape(-1, 2)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0.0, wh[:, :1] - 1.0)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0.0, wh[:, 1:] - 1.0)
    bad = (out[:, 2] - out[:, 0] < 2.0) | (out[:, 3] - out[:, 1] < 2.0)
    out[bad] = b[bad]
    return out


def final_crops(table: ObjectTable, idx: np.ndarray, box2d: np.ndarray, margin: float, size: int) -> np.ndarray:
    """(B, size, size, 3) crops around box2d (B, 4) warped from the cached crops of rows idx:
    cached px -> image px -> final crop px, black outside the cached crop (as outside an image)."""
    out = np.empty((len(idx), size, size, 3), dtype=np.uint8)
    for j, (i, b) in enumerate(zip(idx, box2d)):
        x0c, y0c, sc = table.cache[i]
        t = CropTransform.around_box(b, margin, size)
        s = t.scale / sc
        A = np.array([[s, 0.0, t.scale * (x0c - t.x0)], [0.0, s, t.scale * (y0c - t.y0)]])
        out[j] = cv2.warpAffine(
            table.crops[i],
            A,
            (size, size),
            flags=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
    return out


class _Builder:
    """Accumulates rows image by image."""

    def __init__(self, margin: float, crop_size: int):
        self.margin, self.size = margin * CACHE_FACTOR, cache_size(crop_size)
        self.rows: dict[str, list] = {
            k: []
            for k in (
                "crops",
                "cache",
                "box2d",
                "K",
                "image_size",
                "category",
                "image_id",
                "ann_id",
                "score2d",
                "source",
                "boxes",
            )
        }
        self.rejects: list[dict] = []

    def add(
        self,
        rgb: np.ndarray,
        image: dict,
        box2d: np.ndarray,
        category: str,
        ann_id: int,
        score: float,
        source: str,
        box: Box3D | None,
    ) -> None:
        t = CropTransform.around_box(box2d, self.margin, self.size)
        values = (
            crop_image(rgb, t),
            (t.x0, t.y0, t.scale),
            box2d,
            np.asarray(image["K"], dtype=np.float64),
            (int(image["width"]), int(image["height"])),
            category,
            int(image["id"]),
            int(ann_id),
            float(score),
            source,
            box,
        )
        for key, v in zip(self.rows, values):
            self.rows[key].append(v)

    def reject(self, source: str, record: str, reason: str) -> None:
        self.rejects.append({"source": source, "record": record, "reason": reason})

    def build(self) -> ObjectTable:
        r = self.rows
        n = len(r["image_id"])
        return ObjectTable(
            np.stack(r["crops"]) if n else np.zeros((0, self.size, self.size, 3), np.uint8),
            np.asarray(r["cache"], dtype=np.float64).reshape(-1, 3),
            np.asarray(r["box2d"], dtype=np.float64).reshape(-1, 4),
            np.asarray(r["K"], dtype=np.float64).reshape(-1, 3, 3),
            np.asarray(r["image_size"], dtype=np.int64).reshape(-1, 2),
            r["category"],
            np.asarray(r["image_id"], dtype=np.int64),
            np.asarray(r["ann_id"], dtype=np.int64),
            np.asarray(r["score2d"], dtype=np.float64),
            r["source"],
            r["boxes"],
            self.rejects,
        )


def usable_box(b: np.ndarray | None, image: dict, min_px: float) -> str:
    """'' when the clipped box is at least min_px on both sides, else the reason."""
    if b is None:
        return "2D box field unset (not visible)"
    w, h = min(b[2], image["width"] - 1) - max(b[0], 0), min(b[3], image["height"] - 1) - max(b[1], 0)
    return "" if min(w, h) >= min_px else f"2D box {w:.1f} x {h:.1f} px inside the image < {min_px:g} px"


def add_annotations(
    builder: _Builder,
    ds: Omni3DDataset,
    image_root: Path,
    mode: str,
    min_px: float,
    labelled: bool,
    max_truncation: float,
    ignore: tuple[str, ...],
) -> None:
    """Rows of one dataset's annotations (GT 2D boxes); with `labelled`, only usable 3D labels."""
    by_image = ds.annotations_by_image()
    for image in ds.images:
        anns, rgb = by_image.get(int(image["id"]), []), None
        for ann in anns:
            record = f"annotation {ann['id']}"
            why = annotation_problem(ann, image, mode, min_px, labelled, max_truncation, ignore)
            if why:
                builder.reject(ds.path, record, why)
                continue
            rgb = read_rgb(image_root / image["file_path"]) if rgb is None else rgb
            b = clip_to_image(annotation_box2d(ann, mode), image)
            builder.add(
                rgb, image, b, ann["category_name"], ann["id"], 1.0, ds.path, annotation_box(ann) if labelled else None
            )


def annotation_problem(
    ann: dict, image: dict, mode: str, min_px: float, labelled: bool, max_truncation: float, ignore: tuple[str, ...]
) -> str:
    """Why an annotation cannot be a row ('' when it can)."""
    if ann["category_name"] in ignore:
        return f"ignored category {ann['category_name']!r}"
    why = usable_box(annotation_box2d(ann, mode), image, min_px)
    if why or not labelled:
        return why
    if not ann.get("valid3D", True) or ann.get("behind_camera", False):
        return "no valid 3D box in front of the camera (valid3D false or behind_camera)"
    if float(ann.get("truncation", 0.0)) > max_truncation:
        return f"truncation {float(ann['truncation']):.2f} > {max_truncation:g}"
    return ""


def clip_to_image(b: np.ndarray, image: dict) -> np.ndarray:
    w, h = image["width"], image["height"]
    return np.array([max(b[0], 0.0), max(b[1], 0.0), min(b[2], w - 1.0), min(b[3], h - 1.0)])


def add_detections(
    builder: _Builder, ds: Omni3DDataset, image_root: Path, dets: list[dict], det_path: str, min_px: float
) -> None:
    """Rows of supplied 2D detections (results records on this dataset's images)."""
    images = ds.image_by_id()
    by_image: dict[int, list[tuple[int, dict]]] = {}
    for i, d in enumerate(dets):
        if int(d["image_id"]) in images:
            by_image.setdefault(int(d["image_id"]), []).append((i, d))
    for image_id, group in by_image.items():
        image, rgb = images[image_id], None
        for i, d in group:
            x, y, w, h = (float(v) for v in d["bbox"])
            b = np.array([x, y, x + w, y + h])
            why = usable_box(b, image, min_px)
            if why:
                builder.reject(det_path, f"prediction[{i}]", why)
                continue
            rgb = read_rgb(image_root / image["file_path"]) if rgb is None else rgb
            builder.add(
                rgb,
                image,
                clip_to_image(b, image),
                d.get("category_name", ""),
                -1,
                float(d.get("score", 1.0)),
                ds.path,
                None,
            )


def read_objects(
    datasets: list[Path],
    image_root: str | Path,
    mode: str = "tight",
    crop_size: int = 64,
    margin: float = 1.3,
    min_px: float = 4.0,
    labelled: bool = True,
    max_truncation: float = 1.0,
    ignore: tuple[str, ...] = ("dontcare",),
    detections: str | Path | None = None,
) -> ObjectTable:
    """All rows of the dataset files: GT 2D boxes (labelled: with their 3D targets), or the
    supplied 2D detections on those files' images."""
    if mode not in BOX_FIELDS:
        raise ValueError(f"2D box field must be one of {sorted(BOX_FIELDS)}, got {mode!r}")
    builder = _Builder(margin, crop_size)
    dets = load_results(detections)[0] if detections else None
    for path in datasets:
        ds = load_omni3d(path)
        if dets is None:
            add_annotations(builder, ds, Path(image_root), mode, min_px, labelled, max_truncation, ignore)
        else:
            add_detections(builder, ds, Path(image_root), dets, str(detections), min_px)
    return builder.build()


__all__ = [
    "BOX_FIELDS",
    "ObjectTable",
    "annotation_box2d",
    "cache_size",
    "final_crops",
    "geometric_features",
    "jitter_box",
    "read_objects",
]

"""Omni3D evaluation settings and ground-truth rules (docs/omni3d_kitti_spec.md §1.5, §1.6, §2.2).

* `Omni3DFilter`: the GT filter of Omni3D's `do_test` (test thresholds: truncation 0.33333333,
  visibility 0.33333333, 2D height in (0.0625 H, 1.5 H), max depth 1e8, truncated 2D boxes).
* `is_ignore(ann, image_height, filt)`: the 11 ignore rules, in the reference order.
* `eval_box2d(ann, filt)`: the annotation's evaluation 2D box (trunc -> proj -> tight), or None
  when it has none (the annotation is then dropped, not even an ignore region).
* `DATASET_CATEGORIES` / `dataset_categories(name)`: the per-split category sets of Omni3D's
  `get_omni3d_categories`, used for the per-dataset "Omni3D AP3D" (e.g. 5 KITTI classes).
* `DEFAULT_GROUPS`: the pooled summary rows Omni3D / Omni3D_In / Omni3D_Out as sets of dataset
  names; a group's categories are the union of its datasets' category sets.
* `Omni3DEvalParams`: IoU thresholds 0.05:0.05:0.50, 101 recall points, maxDets 100, depth
  ranges all/near/medium/far, proximity threshold 0.3 for datasets named like Objectron / SUNRGBD.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..categories import IGNORE_NAMES, OMNI3D_50_NAMES

_KITTI = ("pedestrian", "car", "cyclist", "van", "truck")
_NUSCENES = ("pedestrian", "car", "truck", "traffic cone", "barrier", "motorcycle", "bicycle", "bus", "trailer")
_OBJECTRON = ("bicycle", "books", "bottle", "camera", "cereal box", "chair", "cup", "laptop", "shoes")
_ARKIT = (
    "table",
    "bed",
    "sofa",
    "television",
    "refrigerator",
    "chair",
    "oven",
    "machine",
    "stove",
    "shelves",
    "sink",
    "cabinet",
    "bathtub",
    "toilet",
)
_HYPERSIM_TEST = (
    "books",
    "chair",
    "towel",
    "blinds",
    "window",
    "lamp",
    "shelves",
    "mirror",
    "sink",
    "cabinet",
    "bathtub",
    "door",
    "desk",
    "box",
    "bookcase",
    "picture",
    "table",
    "counter",
    "bed",
    "night stand",
    "pillow",
    "sofa",
    "television",
    "floor mat",
    "curtain",
    "clothes",
    "stationery",
    "refrigerator",
)
_HYPERSIM = _HYPERSIM_TEST + ("toilet",)
_SUNRGBD = _HYPERSIM + ("bicycle", "bottle", "cup", "laptop", "shoes", "bin", "stove", "oven", "machine")

# Omni3D's get_omni3d_categories: a full split name ("Hypersim_test") wins over the base name.
DATASET_CATEGORIES: dict[str, frozenset[str]] = {
    "KITTI": frozenset(_KITTI),
    "nuScenes": frozenset(_NUSCENES),
    "Objectron": frozenset(_OBJECTRON),
    "ARKitScenes": frozenset(_ARKIT),
    "Hypersim": frozenset(_HYPERSIM),
    "Hypersim_test": frozenset(_HYPERSIM_TEST),  # "Hypersim test annotation does not contain toilet"
    "SUNRGBD": frozenset(_SUNRGBD),
}
assert [len(DATASET_CATEGORIES[k]) for k in DATASET_CATEGORIES] == [5, 9, 9, 14, 29, 28, 38]

# Pooled summary rows: group name -> dataset base names (info.name). Real Omni3D names by default:
# the union of the member sets gives exactly omni3d (50), omni3d_in (38) and omni3d_out (11).
DEFAULT_GROUPS: dict[str, tuple[str, ...]] = {
    "Omni3D": ("KITTI", "nuScenes", "SUNRGBD", "Hypersim", "ARKitScenes", "Objectron"),
    "Omni3D_In": ("SUNRGBD", "Hypersim", "ARKitScenes"),
    "Omni3D_Out": ("KITTI", "nuScenes"),
}

# Datasets (substring of the dataset name) that are not exhaustively annotated: proximity rule.
PROXIMITY_DATASETS = ("Objectron", "SUNRGBD")


def dataset_categories(full_name: str, base_name: str) -> frozenset[str] | None:
    """Omni3D's registered category set of a dataset split, or None for a non-Omni3D name."""
    return DATASET_CATEGORIES.get(full_name, DATASET_CATEGORIES.get(base_name))


@dataclass(frozen=True)
class Omni3DFilter:
    """GT filter settings of Omni3D's evaluation (`tools/train_net.py::do_test`)."""

    category_names: tuple[str, ...] = OMNI3D_50_NAMES
    """Evaluated classes; a dataset evaluates the classes of its `categories` list among these."""
    ignore_names: tuple[str, ...] = IGNORE_NAMES
    """Classes that are always ignored (loaded, never evaluated)."""
    truncation_thres: float = 0.33333333
    """Ignore when 0 <= truncation and truncation >= this."""
    visibility_thres: float = 0.33333333
    """Ignore when 0 <= visibility and visibility <= this."""
    min_height_thres: float = 0.0625
    """Ignore when the 2D box height <= this x image height."""
    max_height_thres: float = 1.50
    """Ignore when the 2D box height >= this x image height."""
    max_depth: float = 1e8
    """Ignore when center_cam z > this (metres)."""
    modal_2D_boxes: bool = False
    """Use bbox2D_tight (when set) for the height rule and the evaluation 2D box."""
    trunc_2D_boxes: bool = True
    """Use bbox2D_trunc (when set) before bbox2D_proj."""

    def __post_init__(self) -> None:
        if not self.category_names:
            raise ValueError("category_names must not be empty")
        if isinstance(self.ignore_names, str):
            raise ValueError("ignore_names must be a list of names, not one string")


@dataclass(frozen=True)
class Omni3DEvalParams:
    """Omni3DParams in 3D mode plus the aggregation settings."""

    filter: Omni3DFilter = field(default_factory=Omni3DFilter)
    iou_thresholds: tuple[float, ...] = tuple(np.linspace(0.05, 0.5, 10).tolist())
    """3D IoU thresholds (a match needs IoU >= t)."""
    recall_thresholds: tuple[float, ...] = tuple(np.linspace(0.0, 1.0, 101).tolist())
    max_dets: int = 100
    """Detections kept per image and category, by score."""
    depth_ranges: tuple[tuple[str, float, float], ...] = (
        ("all", 0.0, 1e5),
        ("near", 0.0, 10.0),
        ("medium", 10.0, 35.0),
        ("far", 35.0, 1e5),
    )
    """(label, lo, hi) in metres; both ends inclusive. The first must be 'all'."""
    summary_thresholds: tuple[float, ...] = (0.15, 0.25, 0.50)
    proximity_thresh: float = 0.3
    proximity_datasets: tuple[str, ...] = PROXIMITY_DATASETS
    groups: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(DEFAULT_GROUPS))
    zero_id_quirk: bool = True
    """pycocotools counts a match to a GT whose annotation id is 0 as unmatched; keep it (parity)."""

    def __post_init__(self) -> None:
        if self.depth_ranges[0][0] != "all":
            raise ValueError("the first depth range must be 'all'")
        if self.max_dets < 1:
            raise ValueError(f"max_dets must be >= 1, got {self.max_dets}")
        for t in self.summary_thresholds:
            if not np.any(np.isclose(t, self.iou_thresholds)):
                raise ValueError(f"summary threshold {t} is not one of the IoU thresholds")

    @property
    def ranges_array(self) -> np.ndarray:
        return np.array([[lo, hi] for _, lo, hi in self.depth_ranges], dtype=np.float64)  # (A, 2)


def _is_set(box) -> bool:
    """A 2D box field that is present and not the unset [-1, -1, -1, -1]."""
    return box is not None and list(box) != [-1, -1, -1, -1]


def height_box2d(ann: dict, filt: Omni3DFilter) -> list[float] | None:
    """The XYXY box whose height the ignore rule reads: tight (modal), trunc, then proj.

    The reference falls back to the COCO `bbox` when bbox2D_proj is missing; these records have
    no `bbox`, so a missing proj falls back to the tight box."""
    tight, trunc, proj = ann.get("bbox2D_tight"), ann.get("bbox2D_trunc"), ann.get("bbox2D_proj")
    if filt.modal_2D_boxes and tight is not None and tight[0] != -1:
        return tight
    if filt.trunc_2D_boxes and _is_set(trunc):
        return trunc
    if proj is not None:
        return proj
    return tight


def eval_box2d(ann: dict, filt: Omni3DFilter) -> list[float] | None:
    """The evaluation 2D box (XYXY): trunc if set, else proj if x1 != -1, else tight if x1 != -1;
    the tight box replaces it when modal. None: the annotation has no 2D box and is dropped."""
    tight, trunc, proj = ann.get("bbox2D_tight"), ann.get("bbox2D_trunc"), ann.get("bbox2D_proj")
    if filt.trunc_2D_boxes and _is_set(trunc):
        box = trunc
    elif proj is not None and proj[0] != -1:
        box = proj
    elif tight is not None and tight[0] != -1:
        box = tight
    else:
        return None
    if filt.modal_2D_boxes and tight is not None and tight[0] != -1:
        return tight
    return box


def is_ignore(ann: dict, image_height: float, filt: Omni3DFilter) -> bool:
    """Omni3D's is_ignore with these settings. Unknown (-1 or missing) counts never ignore."""
    if ann.get("behind_camera", False) or not ann.get("valid3D", True):
        return True
    dims = ann["dimensions"]
    if min(dims) <= 0 or ann["center_cam"][2] > filt.max_depth:
        return True
    if ann.get("lidar_pts", -1) == 0 or ann.get("segmentation_pts", -1) == 0 or ann.get("depth_error", -1) > 0.5:
        return True
    box = height_box2d(ann, filt)
    h2d = (box[3] - box[1]) if box is not None else 0.0
    if h2d <= filt.min_height_thres * image_height or h2d >= filt.max_height_thres * image_height:
        return True
    trunc, vis = ann.get("truncation", -1), ann.get("visibility", -1)
    if 0 <= trunc and trunc >= filt.truncation_thres:
        return True
    if 0 <= vis and vis <= filt.visibility_thres:
        return True
    return ann["category_name"] in filt.ignore_names

"""Omni3D AP3D: Omni3D's evaluator (Cube R-CNN `omni3d_evaluation.py`, 3D mode), re-implemented.

    refineany3d eval omni3d --gt KITTI_test.json SUNRGBD_test.json --pred results.json --out ap.json

`evaluate_omni3d(datasets, predictions, params)` evaluates each dataset JSON alone (its own
categories, its own ignore flags) and then pools the per-image results of all of them into one
PR curve per category, as `Omni3DEvaluationHelper.summarize_all` does. The rules are those of
docs/omni3d_kitti_spec.md §1.6 and §2 (listed with the deviations in docs/evaluation.md):

* GT: `omni3d_rules.is_ignore` with the test thresholds; annotations without any 2D box are
  dropped; only classes of the dataset's `categories` list that are in `category_names` count.
* Predictions: Omni3D results records (global Omni3D `category_id`, `score`, `bbox` XYWH,
  `bbox3D` corners or center_cam / dimensions / pose). A prediction of a class outside its
  dataset's list is dropped and counted. Depth for the ranges = mean z of the 8 corners.
* 3D IoU: exact (`box3d_iou_paired` on every detection x GT pair of each image and category);
  a detection failing pytorch3d's coplanarity / non-zero-area checks gets IoU 0.
* Matching: COCO greedy by score per IoU threshold (0.05:0.05:0.50), maxDets 100, depth ranges
  near [0, 10], medium [10, 35], far [35, 1e5] (ends inclusive); proximity rule (IoU2D > 0.3)
  for datasets whose name contains Objectron or SUNRGBD.
* Summary: AP3D, AP3D@15/25/50, AP3D-N/M/F (x 100), per-category AP, per-dataset Omni3D AP3D
  over the dataset's Omni3D category set, and the pooled group rows Omni3D / Omni3D_In /
  Omni3D_Out (NaN, written as null, unless every class of the group was evaluated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, GeometryError
from ..geometry import cuboid_corners
from ..geometry.iou import box3d_iou_paired
from ..io.atomic import atomic_write_json
from ..io.omni3d import Omni3DDataset, load_omni3d, load_results
from .coco import GroupEvals, accumulate, match_groups, mean_precision
from .omni3d_rules import Omni3DEvalParams, dataset_categories, eval_box2d, is_ignore

# pytorch3d's box faces and triangles (iou_box3d.py), for the detection validity check.
BOX_PLANES = np.array([[0, 1, 2, 3], [3, 2, 6, 7], [0, 1, 5, 4], [0, 3, 7, 4], [1, 2, 6, 5], [4, 5, 6, 7]])
BOX_TRIANGLES = np.array(
    [
        [0, 1, 2],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [1, 5, 6],
        [1, 6, 2],
        [0, 4, 7],
        [0, 7, 3],
        [3, 2, 6],
        [3, 6, 7],
        [0, 1, 5],
        [0, 4, 5],
    ]
)
EPS_COPLANAR = 1e-4  # metres, Omni3D's box3d_overlap
EPS_NONZERO = 1e-8  # square metres


# --------------------------------------------------------------------------------------------
# Ground truth and detections of one dataset, as flat arrays
# --------------------------------------------------------------------------------------------


@dataclass
class DatasetGT:
    """One dataset JSON's evaluated GT, sorted by (category, image, file order)."""

    name: str  # "<info.name>_<info.split>", e.g. KITTI_test
    base: str  # info.name, e.g. KITTI
    path: str
    cat_ids: np.ndarray  # (K,) sorted evaluated category ids
    cat_names: dict[int, str]
    image_ids: np.ndarray  # (I,) sorted
    cat: np.ndarray  # (G,) int64
    image: np.ndarray  # (G,) int64
    ann_id: np.ndarray  # (G,) int64
    ignore: np.ndarray  # (G,) bool
    depth: np.ndarray  # (G,) centre z
    box2d: np.ndarray  # (G, 4) XYXY evaluation box
    corners: np.ndarray  # (G, 8, 3)
    usable: np.ndarray  # (G,) bool: the 3D box can be intersected (else IoU 0)
    counts: dict = field(default_factory=dict)


@dataclass
class DatasetDT:
    """One dataset's detections, sorted by (category, image, -score, file order)."""

    cat: np.ndarray  # (D,) int64
    image: np.ndarray  # (D,) int64
    score: np.ndarray  # (D,)
    depth: np.ndarray  # (D,) mean z of the corners
    box2d: np.ndarray  # (D, 4) XYXY
    corners: np.ndarray  # (D, 8, 3)
    usable: np.ndarray  # (D,) bool
    counts: dict = field(default_factory=dict)


def dataset_names(ds: Omni3DDataset) -> tuple[str, str]:
    """(full name, base name): ("KITTI_test", "KITTI") from info.name / info.split or the file stem."""
    info = ds.info if isinstance(ds.info, dict) else {}
    name, split = info.get("name"), info.get("split")
    if not name:
        stem = Path(ds.path).stem
        return stem, stem.rsplit("_", 1)[0]
    if split and not str(name).endswith(f"_{split}"):
        return f"{name}_{split}", str(name)
    return str(name), str(name)


def evaluated_categories(ds: Omni3DDataset, names: tuple[str, ...]) -> dict[int, str]:
    """id -> name of the dataset's categories that are evaluated (its list, filtered by names).

    A file without a `categories` list takes the (id, name) pairs of its annotations."""
    rows = ds.categories or [{"id": a["category_id"], "name": a["category_name"]} for a in ds.annotations]
    out: dict[int, str] = {}
    for row in rows:
        cid, cname = int(row["id"]), str(row["name"])
        if out.get(cid, cname) != cname:
            raise DataError(ds.path, f"category id {cid}", f"named both {out[cid]!r} and {cname!r}")
        if cname in names:
            out[cid] = cname
    return dict(sorted(out.items()))


def _parametric_corners(center, dims, R) -> np.ndarray:
    return cuboid_corners(np.asarray(center, float), np.asarray(dims, float), np.asarray(R, float))[0]  # (8, 3)


def _gt_corners(ann: dict) -> np.ndarray:
    """The GT box corners (8, 3): bbox3D_cam as the reference uses, else built from the box
    fields; zeros (unusable) for an annotation without a valid 3D box."""
    if not ann.get("valid3D", True) or min(ann.get("dimensions", [-1])) <= 0:
        return np.zeros((8, 3))
    if "bbox3D_cam" in ann:
        return np.asarray(ann["bbox3D_cam"], dtype=np.float64)
    return _parametric_corners(ann["center_cam"], ann["dimensions"], ann["R_cam"])


def prepare_gt(ds: Omni3DDataset, params: Omni3DEvalParams) -> DatasetGT:
    """Filter and flag the dataset's GT (Omni3D.__init__ with the test filter settings)."""
    filt = params.filter
    name, base = dataset_names(ds)
    cats = evaluated_categories(ds, filt.category_names)
    keep_names = set(filt.category_names) | set(filt.ignore_names)
    heights = {int(im["id"]): float(im["height"]) for im in ds.images}
    counts = {
        "annotations": len(ds.annotations),
        "evaluated": 0,
        "ignored": 0,
        "no_2d_box": 0,
        "other_category": 0,
        "id_zero": 0,
    }
    rows = []
    for ann in ds.annotations:
        if ann["category_name"] not in keep_names or int(ann["category_id"]) not in cats:
            counts["other_category"] += 1  # includes ignore-name classes: loaded, never evaluated
            continue
        box = eval_box2d(ann, filt)
        if box is None:
            counts["no_2d_box"] += 1
            continue
        ignore = is_ignore(ann, heights[int(ann["image_id"])], filt)
        depth = float(ann["center_cam"][2]) if "center_cam" in ann else -1.0
        rows.append(
            (int(ann["category_id"]), int(ann["image_id"]), int(ann["id"]), ignore, depth, box, _gt_corners(ann))
        )
        counts["evaluated"] += 1
        counts["ignored"] += int(ignore)
        counts["id_zero"] += int(int(ann["id"]) == 0)
    return _gt_arrays(ds, name, base, cats, heights, rows, counts)


def _gt_arrays(ds, name, base, cats, heights, rows, counts) -> DatasetGT:
    order = sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1], i))
    rows = [rows[i] for i in order]
    corners = np.array([r[6] for r in rows], dtype=np.float64).reshape(-1, 8, 3)  # (G, 8, 3)
    return DatasetGT(
        name=name,
        base=base,
        path=ds.path,
        cat_ids=np.array(list(cats), dtype=np.int64),
        cat_names=cats,
        image_ids=np.array(sorted(heights), dtype=np.int64),
        cat=np.array([r[0] for r in rows], dtype=np.int64),
        image=np.array([r[1] for r in rows], dtype=np.int64),
        ann_id=np.array([r[2] for r in rows], dtype=np.int64),
        ignore=np.array([r[3] for r in rows], dtype=bool),
        depth=np.array([r[4] for r in rows], dtype=np.float64),
        box2d=np.array([r[5] for r in rows], dtype=np.float64).reshape(-1, 4),
        corners=corners,
        usable=_intersectable(corners),
        counts=counts,
    )


def _intersectable(corners: np.ndarray) -> np.ndarray:
    """(N,) True for boxes box3d_iou accepts (planar faces, non-zero volume), checked in one
    call, box by box only when that call refuses some box."""
    n = corners.shape[0]
    ok = np.abs(corners).reshape(n, -1).max(axis=1, initial=0.0) > 0 if n else np.zeros(0, bool)
    if not ok.any():
        return ok
    try:
        box3d_iou_paired(corners[ok], corners[ok])
        return ok
    except GeometryError:
        pass
    for i in np.flatnonzero(ok):
        try:
            box3d_iou_paired(corners[i : i + 1], corners[i : i + 1])
        except GeometryError:
            ok[i] = False
    return ok


def reference_valid(corners: np.ndarray) -> np.ndarray:
    """(N,) pytorch3d / Omni3D detection checks: on each of the 6 faces the 4th corner lies within
    1e-4 m of the plane through the first three, and all 12 triangles have area > 1e-8."""

    def unit(v):
        return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)  # F.normalize

    v = corners[:, BOX_PLANES]  # (N, 6, 4, 3)
    normal = unit(np.cross(unit(v[:, :, 1] - v[:, :, 0]), unit(v[:, :, 2] - v[:, :, 0])))  # (N, 6, 3)
    off_plane = np.abs(np.sum((v[:, :, 3] - v[:, :, 0]) * normal, axis=-1))  # (N, 6)
    t = corners[:, BOX_TRIANGLES]  # (N, 12, 3, 3)
    area = np.linalg.norm(np.cross(t[:, :, 1] - t[:, :, 0], t[:, :, 2] - t[:, :, 0]), axis=-1) / 2  # (N, 12)
    return np.all(off_plane < EPS_COPLANAR, axis=1) & np.all(area > EPS_NONZERO, axis=1)


def _pred_box(pred: dict) -> tuple[np.ndarray, list]:
    """(corners (8, 3): bbox3D as given, else built from the box; [center_cam, dimensions, pose])."""
    fields = [pred["center_cam"], pred["dimensions"], pred.get("pose", pred.get("R_cam"))]
    if "bbox3D" not in pred:
        return _parametric_corners(*fields), fields
    given = np.asarray(pred["bbox3D"], dtype=np.float64)
    if given.shape != (8, 3) or not np.all(np.isfinite(given)):
        raise ValueError(f"bbox3D must be 8 x 3 finite corners, got shape {given.shape}")
    return given, fields


def prepare_detections(gt: DatasetGT, preds: list[tuple[int, dict]], pred_path: str) -> DatasetDT:
    """Detections of one dataset: keep those of its evaluated classes; corners, depth, 2D box."""
    rows, rebuilt, dropped = [], [], 0
    for index, pred in preds:
        cid = int(pred["category_id"])
        if cid not in gt.cat_names:
            dropped += 1
            continue
        name = pred.get("category_name")
        if name is not None and name != gt.cat_names[cid]:
            raise DataError(
                pred_path,
                f"prediction[{index}]",
                f"category_id {cid} is {gt.cat_names[cid]!r} in {gt.path}, but category_name is {name!r}",
            )
        try:
            corners, box_fields = _pred_box(pred)
        except (ValueError, KeyError) as e:
            raise DataError(pred_path, f"prediction[{index}]", str(e)) from None
        x, y, w, h = (float(v) for v in pred["bbox"])
        rows.append((cid, int(pred["image_id"]), float(pred["score"]), index, [x, y, x + w, y + h], corners))
        rebuilt.append(box_fields)
    order = sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1], -rows[i][2], rows[i][3]))
    corners = np.array([rows[i][5] for i in order], dtype=np.float64).reshape(-1, 8, 3)  # (D, 8, 3)
    usable, n_rebuilt = _detection_boxes(corners, [rebuilt[i] for i in order])
    counts = {
        "predictions": len(preds),
        "evaluated": len(rows),
        "dropped_category_not_in_dataset": dropped,
        "boxes_invalid_iou0": int((~usable).sum()),
        "boxes_rebuilt_from_pose": n_rebuilt,
    }
    return DatasetDT(
        cat=np.array([rows[i][0] for i in order], dtype=np.int64),
        image=np.array([rows[i][1] for i in order], dtype=np.int64),
        score=np.array([rows[i][2] for i in order], dtype=np.float64),
        depth=corners[:, :, 2].mean(axis=1),
        box2d=np.array([rows[i][4] for i in order]).reshape(-1, 4),
        corners=corners,
        usable=usable,
        counts=counts,
    )


def _detection_boxes(corners: np.ndarray, box_fields: list[list]) -> tuple[np.ndarray, int]:
    """Usable mask (D,) after pytorch3d's checks. A box that passes them but that box3d_iou's
    planarity tolerance (relative to the box size) refuses is replaced in place by the corners
    of its center_cam / dimensions / pose (same box, exactly planar); returns how many were."""
    ref_ok = reference_valid(corners)  # (D,)
    usable = ref_ok & _intersectable(corners)
    fix = np.flatnonzero(ref_ok & ~usable)
    for i in fix:
        corners[i] = _parametric_corners(*box_fields[i])
    if fix.size:
        usable[fix] = _intersectable(corners[fix])
    return usable, int(fix.size)


# --------------------------------------------------------------------------------------------
# Groups, IoU and matching
# --------------------------------------------------------------------------------------------


@dataclass
class Groups:
    """(category, image) groups of one dataset with their GT / kept-detection slices."""

    cat: np.ndarray  # (n,) int64
    gs: np.ndarray  # (n,) GT start
    gn: np.ndarray  # (n,) GT count
    ds: np.ndarray  # (n,) start in the kept detections
    dn: np.ndarray  # (n,) kept detections (<= maxDets)
    iou_start: np.ndarray  # (n,) start of the group's (dn, gn) block in the flat IoU array
    kept: np.ndarray  # (D_kept,) indices into DatasetDT of the kept detections, group order


def build_groups(gt: DatasetGT, dt: DatasetDT, max_dets: int) -> Groups:
    """Groups in COCOeval order (category, then image id) and the top-maxDets detections."""
    n_img = max(gt.image_ids.size, 1)
    gkey = np.searchsorted(gt.cat_ids, gt.cat) * n_img + np.searchsorted(gt.image_ids, gt.image)  # (G,)
    dkey = np.searchsorted(gt.cat_ids, dt.cat) * n_img + np.searchsorted(gt.image_ids, dt.image)  # (D,)
    keys = np.union1d(gkey, dkey)  # (n,) sorted: category-major, image-minor
    gs = np.searchsorted(gkey, keys, "left")
    gn = np.searchsorted(gkey, keys, "right") - gs
    d0 = np.searchsorted(dkey, keys, "left")
    d_all = np.searchsorted(dkey, keys, "right") - d0
    dn = np.minimum(d_all, max_dets)
    ds = np.concatenate([[0], np.cumsum(dn)[:-1]]).astype(np.int64) if keys.size else np.zeros(0, np.int64)
    kept = np.repeat(d0, dn) + (np.arange(int(dn.sum())) - np.repeat(ds, dn))  # (D_kept,)
    pairs = dn * gn
    iou_start = np.concatenate([[0], np.cumsum(pairs)[:-1]]).astype(np.int64) if keys.size else ds
    cat = gt.cat_ids[keys // n_img] if keys.size else np.zeros(0, np.int64)
    return Groups(cat, gs.astype(np.int64), gn.astype(np.int64), ds, dn.astype(np.int64), iou_start, kept)


def _pair_indices(groups: Groups) -> tuple[np.ndarray, np.ndarray]:
    """For every (detection, GT) pair of every group, in the flat row-major layout: the kept
    detection index and the GT index, (P,) each."""
    pairs = groups.dn * groups.gn
    total = int(pairs.sum())
    grp = np.repeat(np.arange(pairs.size), pairs)  # (P,)
    local = np.arange(total) - np.repeat(groups.iou_start, pairs)  # (P,)
    gn = groups.gn[grp]
    return groups.ds[grp] + local // gn, groups.gs[grp] + local % gn


def _iou_2d_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU (P,) of XYXY pairs a[i], b[i], pycocotools' box IoU (no +1, iscrowd 0)."""
    iw = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    inter = np.where((iw > 0) & (ih > 0), iw * ih, 0.0)
    union = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def pair_overlaps(gt: DatasetGT, dt: DatasetDT, groups: Groups, proximity: bool, prox_thresh: float):
    """Flat 3D IoU (P,) of all in-group pairs and the proximity flags (P,) (IoU2D > threshold)."""
    pd, pg = _pair_indices(groups)
    pd = groups.kept[pd]  # (P,) index into DatasetDT
    iou = np.zeros(pd.size)  # (P,)
    ok = dt.usable[pd] & gt.usable[pg]
    if ok.any():
        iou[ok] = box3d_iou_paired(dt.corners[pd[ok]], gt.corners[pg[ok]])
    prox = _iou_2d_pairs(dt.box2d[pd], gt.box2d[pg]) > prox_thresh if proximity else np.zeros(pd.size, bool)
    return iou, prox


def evaluate_dataset(gt: DatasetGT, dt: DatasetDT, params: Omni3DEvalParams) -> tuple[GroupEvals, dict]:
    """COCO matching of one dataset for every depth range and IoU threshold."""
    groups = build_groups(gt, dt, params.max_dets)
    proximity = any(s in gt.name for s in params.proximity_datasets)
    iou, prox = pair_overlaps(gt, dt, groups, proximity, params.proximity_thresh)
    thr = np.asarray(params.iou_thresholds, dtype=np.float64)
    ranges = params.ranges_array
    n_kept = groups.kept.size
    matched = np.zeros((ranges.shape[0], thr.size, n_kept), dtype=bool)
    ignored = np.zeros_like(matched)
    npig = np.zeros((groups.cat.size, ranges.shape[0]), dtype=np.int64)
    if groups.cat.size:
        match_groups(
            groups.gs,
            groups.gn,
            groups.ds,
            groups.dn,
            groups.iou_start,
            np.full(groups.cat.size, proximity),
            gt.ignore,
            gt.depth,
            gt.ann_id == 0,
            dt.depth[groups.kept],
            iou,
            prox,
            ranges,
            thr,
            params.zero_id_quirk,
            matched,
            ignored,
            npig,
        )
    evals = GroupEvals(groups.cat, npig, dt.cat[groups.kept], dt.score[groups.kept], matched, ignored)
    info = {"proximity_rule": proximity, "beyond_max_dets": int(dt.cat.size - n_kept)}
    return evals, info


# --------------------------------------------------------------------------------------------
# Summaries
# --------------------------------------------------------------------------------------------


def _finite_or_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def summarize(precision: np.ndarray, params: Omni3DEvalParams) -> dict[str, float]:
    """COCO summarize in 3D mode (x 100, NaN when nothing is defined): AP3D over all thresholds,
    AP3D@15/25/50 at one threshold, AP3D-N/M/F over the near / medium / far ranges."""
    thr = np.asarray(params.iou_thresholds)
    out = {"AP3D": 100 * mean_precision(precision[:, :, :, 0])}
    for t in params.summary_thresholds:
        out[f"AP3D@{round(100 * t)}"] = 100 * mean_precision(precision[np.isclose(t, thr)][:, :, :, 0])
    for a, (label, _, _) in enumerate(params.depth_ranges[1:], start=1):
        out[f"AP3D-{label[0].upper()}"] = 100 * mean_precision(precision[:, :, :, a])
    return out


def per_category_ap(precision: np.ndarray, cat_ids: np.ndarray) -> dict[int, float]:
    """AP-<category> = mean of precision[:, :, k, all] > -1, x 100; NaN for an absent category."""
    return {int(c): 100 * mean_precision(precision[:, :, k, 0]) for k, c in enumerate(cat_ids)}


def mean_over(ap: dict[str, float], names) -> float:
    """Unweighted mean AP over the names; NaN if the set is empty or any name has no AP."""
    names = sorted(names)
    if not names or any(n not in ap for n in names):
        return float("nan")
    return float(np.mean([ap[n] for n in names]))


def group_categories(params: Omni3DEvalParams, evaluated: list[DatasetGT]) -> dict[str, set[str]]:
    """Category set of each group row: the union of its datasets' Omni3D category sets (for a
    dataset name Omni3D does not know: the classes that dataset's files evaluate)."""
    out = {}
    for group, members in params.groups.items():
        names: set[str] = set()
        for member in members:
            known = dataset_categories(member, member)
            if known is not None:
                names |= known
            for gt in evaluated:
                if gt.base == member and known is None:
                    names |= set(gt.cat_names.values())
        out[group] = names
    return out


def _named(ap_by_id: dict[int, float], names: dict[int, str]) -> dict[str, float]:
    return {names[c]: v for c, v in ap_by_id.items()}


def _dataset_row(gt: DatasetGT, evals: GroupEvals, params: Omni3DEvalParams) -> dict:
    rec = np.asarray(params.recall_thresholds)
    precision, _ = accumulate(evals, gt.cat_ids, rec)
    ap = _named(per_category_ap(precision, gt.cat_ids), gt.cat_names)
    omni_set = dataset_categories(gt.name, gt.base) or set(gt.cat_names.values())
    row = summarize(precision, params)
    row["Omni3D_AP3D"] = mean_over(ap, omni_set)  # the Omni3D table's per-dataset AP3D
    row["per_category"] = ap
    return row


def evaluate_omni3d(
    datasets: list[Omni3DDataset],
    predictions: list[dict],
    params: Omni3DEvalParams | None = None,
    pred_path: str = "<predictions>",
) -> dict:
    """Per-dataset and pooled Omni3D AP3D of `predictions` against the dataset JSONs.

    Every prediction must be on an image of one of the datasets (DataError otherwise)."""
    params = params or Omni3DEvalParams()
    gts = [prepare_gt(ds, params) for ds in datasets]
    by_dataset = _split_predictions(gts, predictions, pred_path)
    per_dataset, parts, counts = {}, [], {"predictions": len(predictions), "datasets": {}}
    for gt, preds in zip(gts, by_dataset):
        dt = prepare_detections(gt, preds, pred_path)
        evals, info = evaluate_dataset(gt, dt, params)
        parts.append(evals)
        per_dataset[gt.name] = _dataset_row(gt, evals, params)
        counts["datasets"][gt.name] = {"gt": gt.counts, "predictions": {**dt.counts, **info}}
    return _pooled_result(gts, parts, per_dataset, counts, params)


def _split_predictions(gts: list[DatasetGT], predictions: list[dict], pred_path: str) -> list[list[tuple[int, dict]]]:
    """Predictions of each dataset (by image id), with their index in the results file."""
    owner: dict[int, int] = {}
    names = [gt.name for gt in gts]
    if len(set(names)) != len(names):
        raise DataError(gts[0].path, None, f"two GT files have the same dataset name: {names}")
    for k, gt in enumerate(gts):
        for img in gt.image_ids.tolist():
            if img in owner:
                raise DataError(gt.path, f"image id {img}", f"also in {gts[owner[img]].path}: ids must be unique")
            owner[img] = k
    out: list[list[tuple[int, dict]]] = [[] for _ in gts]
    for i, pred in enumerate(predictions):
        k = owner.get(int(pred["image_id"]))
        if k is None:
            raise DataError(
                pred_path,
                f"prediction[{i}] (image_id {pred['image_id']})",
                "image is in none of the GT files (results must correspond to the GT set)",
            )
        out[k].append((i, pred))
    return out


def _pooled_result(gts, parts, per_dataset, counts, params) -> dict:
    cat_names: dict[int, str] = {}
    for gt in gts:
        for cid, name in gt.cat_names.items():
            if cat_names.setdefault(cid, name) != name:
                raise DataError(gt.path, f"category id {cid}", f"named {name!r} here but {cat_names[cid]!r} elsewhere")
    cat_ids = np.array(sorted(cat_names), dtype=np.int64)
    pooled = GroupEvals.concat(parts, len(params.depth_ranges), len(params.iou_thresholds))
    precision, _ = accumulate(pooled, cat_ids, np.asarray(params.recall_thresholds))
    ap = _named(per_category_ap(precision, cat_ids), cat_names)
    groups = {g: mean_over(ap, names) for g, names in group_categories(params, gts).items()}
    result = {
        "overall": summarize(precision, params),
        "groups": groups,
        "per_dataset": per_dataset,
        "per_category": ap,
        "counts": counts,
    }
    return _json_safe(result)


def _json_safe(obj):
    """NaN -> None (JSON null), recursively; numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return _finite_or_none(float(obj))
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def evaluate_omni3d_files(
    gt_paths: list[str | Path],
    pred_path: str | Path,
    out_path: str | Path | None = None,
    params: Omni3DEvalParams | None = None,
) -> dict:
    """Load the dataset JSONs and the results JSON, evaluate, and write the result JSON atomically."""
    datasets = [load_omni3d(p) for p in gt_paths]
    predictions, _ = load_results(pred_path)
    result = evaluate_omni3d(datasets, predictions, params, str(pred_path))
    if out_path is not None:
        atomic_write_json(out_path, result, indent=1)
    return result

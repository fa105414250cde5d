"""Paired image-bootstrap confidence intervals of a change in Omni3D AP3D (issue 12 protocol).

The COCO matching of every (category, image) group is computed ONCE per prediction set
(eval.omni3d.evaluate_dataset); a bootstrap replicate then resamples the IMAGES of each
sub-dataset with replacement (stratified), repeats each sampled image's groups and detections
as often as it was drawn, and re-accumulates precision. "Paired": the before and after
prediction sets share every replicate's images, so the CI is that of the difference.

    ci = paired_bootstrap(datasets, before_preds, after_preds, n_boot=500, seed=0)
    ci["overall"]   # {"delta": 2.1, "lo": 1.2, "hi": 3.0, "p_le_0": 0.0}
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coco import GroupEvals, accumulate
from .omni3d import (
    Omni3DEvalParams,
    _split_predictions,
    build_groups,
    evaluate_dataset,
    prepare_detections,
    prepare_gt,
    summarize,
)


@dataclass
class ImageEvals:
    """One dataset's group results, the image index of each group and its detection rows."""

    evals: GroupEvals
    group_image: np.ndarray  # (n_groups,) index into the dataset's sorted image ids
    det_start: np.ndarray  # (n_groups,) first detection row of each group in evals.dt_*
    det_count: np.ndarray  # (n_groups,) kept detections of each group
    n_images: int


def group_images(gt, dt) -> np.ndarray:
    """Image index of each group, in build_groups' (category, image) key order."""
    n_img = max(gt.image_ids.size, 1)
    gkey = np.searchsorted(gt.cat_ids, gt.cat) * n_img + np.searchsorted(gt.image_ids, gt.image)
    dkey = np.searchsorted(gt.cat_ids, dt.cat) * n_img + np.searchsorted(gt.image_ids, dt.image)
    return (np.union1d(gkey, dkey) % n_img).astype(np.int64)


def image_evals(datasets, preds: list[dict], params: Omni3DEvalParams) -> tuple[list[ImageEvals], np.ndarray]:
    """Per dataset ImageEvals (matching computed once), and the pooled category ids."""
    gts = [prepare_gt(ds, params) for ds in datasets]
    out = []
    for gt, part in zip(gts, _split_predictions(gts, preds, "<predictions>")):
        dt = prepare_detections(gt, part, "<predictions>")
        ev, _ = evaluate_dataset(gt, dt, params)
        groups = build_groups(gt, dt, params.max_dets)
        out.append(ImageEvals(ev, group_images(gt, dt), groups.ds, groups.dn, int(gt.image_ids.size)))
    cat_ids = np.array(sorted({c for gt in gts for c in gt.cat_names}), dtype=np.int64)
    return out, cat_ids


def resample(ie: ImageEvals, counts: np.ndarray) -> GroupEvals:
    """The dataset's groups (and their detections) repeated by how often their image was drawn (I,)."""
    ev = ie.evals
    gidx = np.repeat(np.arange(ie.group_image.size), counts[ie.group_image])  # (n',)
    n = ie.det_count[gidx]
    rows = np.repeat(ie.det_start[gidx], n) + (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n))
    return GroupEvals(
        ev.group_cat[gidx],
        ev.group_npig[gidx],
        ev.dt_cat[rows],
        ev.dt_score[rows],
        ev.dt_matched[:, :, rows],
        ev.dt_ignored[:, :, rows],
    )


def ap_of(parts: list[GroupEvals], cat_ids: np.ndarray, params: Omni3DEvalParams) -> float:
    pooled = GroupEvals.concat(parts, len(params.depth_ranges), len(params.iou_thresholds))
    precision, _ = accumulate(pooled, cat_ids, np.asarray(params.recall_thresholds))
    return float(summarize(precision, params)["AP3D"])


def paired_bootstrap(
    datasets,
    before: list[dict],
    after: list[dict],
    n_boot: int = 500,
    seed: int = 0,
    params: Omni3DEvalParams | None = None,
    names: list[str] | None = None,
) -> dict:
    """Delta AP3D (after - before) overall and per dataset with a 95 % percentile CI and the share
    of replicates <= 0; `names` labels the datasets (default their info.name)."""
    params = params or Omni3DEvalParams()
    names = names or [str(ds.info.get("name", k)) for k, ds in enumerate(datasets)]
    (eb, cats), (ea, _) = image_evals(datasets, before, params), image_evals(datasets, after, params)
    rng = np.random.default_rng(seed)
    deltas = np.zeros((n_boot, len(datasets) + 1))
    for b in range(n_boot):
        draws = [np.bincount(rng.integers(0, max(e.n_images, 1), e.n_images), minlength=e.n_images) for e in eb]
        pb = [resample(e, c) for e, c in zip(eb, draws)]
        pa = [resample(e, c) for e, c in zip(ea, draws)]
        deltas[b, 0] = ap_of(pa, cats, params) - ap_of(pb, cats, params)
        for k in range(len(datasets)):
            deltas[b, k + 1] = ap_of([pa[k]], cats, params) - ap_of([pb[k]], cats, params)
    point = [ap_of([e.evals for e in ea], cats, params) - ap_of([e.evals for e in eb], cats, params)]
    point += [ap_of([a.evals], cats, params) - ap_of([b_.evals], cats, params) for a, b_ in zip(ea, eb)]
    out = {}
    for k, key in enumerate(["overall"] + names):
        col = deltas[:, k][np.isfinite(deltas[:, k])]
        out[key] = {
            "delta": round(point[k], 2),
            "lo": round(float(np.percentile(col, 2.5)), 2) if col.size else None,
            "hi": round(float(np.percentile(col, 97.5)), 2) if col.size else None,
            "p_le_0": round(float(np.mean(col <= 0)), 3) if col.size else None,
        }
    out["n_boot"], out["seed"] = n_boot, seed
    return out


__all__ = ["paired_bootstrap"]

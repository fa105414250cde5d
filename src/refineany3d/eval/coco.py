"""COCOeval-style matching and accumulation, as Omni3D's `Omni3Deval` runs them in 3D mode.

The rules are those of docs/omni3d_kitti_spec.md §2.4–2.6 (pycocotools `evaluateImg`,
`accumulate`, `summarize`); docs/evaluation.md lists them with the quirks kept.

Layout. One dataset's detections and ground truth are cut into *groups*, one per (category,
image) pair that has any GT or detection, in the order COCOeval builds `evalImgs` (category,
then image id). GT rows of a group keep their file order; detections are sorted by score
(stable) and cut to maxDets. The IoU of a group is a row-major (D, G) block of one flat array.

`match_groups` (numba, parallel over groups) does the greedy matching for every depth range
and IoU threshold at once and returns, per detection, `matched` and `ignored` flags of shape
(A ranges, T thresholds, N detections) plus the number of non-ignored GT per group and range.
`accumulate` turns any concatenation of such per-dataset results (one dataset, or all of them
pooled as Omni3D's `summarize_all` does) into COCO's precision array (T, R, K, A).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

EPS = np.spacing(1)  # pycocotools' eps in pr = tp / (tp + fp + eps)


@dataclass
class GroupEvals:
    """Per-(category, image) matching results of one or more datasets (COCOeval's evalImgs).

    Rows of `dt_*` appear in COCOeval's order: dataset, then category, then image, then score.
    """

    group_cat: np.ndarray  # (n_groups,) int64 category id of each group
    group_npig: np.ndarray  # (n_groups, A) int64 non-ignored GT per group and range
    dt_cat: np.ndarray  # (N,) int64
    dt_score: np.ndarray  # (N,) float64
    dt_matched: np.ndarray  # (A, T, N) bool: matched to a GT (COCO: dtm != 0)
    dt_ignored: np.ndarray  # (A, T, N) bool

    @staticmethod
    def concat(parts: list[GroupEvals], n_ranges: int, n_thresholds: int) -> GroupEvals:
        """Pool several datasets' results, keeping their order (Omni3D's summarize_all)."""
        if not parts:
            z = np.zeros(0, dtype=np.int64)
            return GroupEvals(
                z,
                np.zeros((0, n_ranges), np.int64),
                z,
                np.zeros(0),
                np.zeros((n_ranges, n_thresholds, 0), bool),
                np.zeros((n_ranges, n_thresholds, 0), bool),
            )
        return GroupEvals(
            np.concatenate([p.group_cat for p in parts]),
            np.concatenate([p.group_npig for p in parts]),
            np.concatenate([p.dt_cat for p in parts]),
            np.concatenate([p.dt_score for p in parts]),
            np.concatenate([p.dt_matched for p in parts], axis=2),
            np.concatenate([p.dt_ignored for p in parts], axis=2),
        )


@njit(cache=True)
def _partition_gt(gt_ig, gt_depth, gs, gn, lo, hi, order, igs):
    """Stable sort of a group's GT by _ignore (non-ignored first), as evaluateImg's mergesort.

    Fills order (local GT index by rank) and igs (_ignore by rank); returns the non-ignored count."""
    k = 0
    for pass_ig in (False, True):
        for j in range(gn):
            d = gt_depth[gs + j]
            ig = gt_ig[gs + j] or d < lo or d > hi
            if ig == pass_ig:
                order[k] = j
                igs[k] = ig
                k += 1
    n_valid = 0
    for r in range(gn):
        if not igs[r]:
            n_valid += 1
    return n_valid


@njit(cache=True)
def _best_gt(iou, prox, use_prox, base, gn, order, igs, gtm, best):
    """evaluateImg's inner loop for one detection: rank of the GT it matches, or -1.

    Walk GT in rank order; skip GT out of proximity or already matched; stop once a
    non-ignored GT is held and the ignored ones begin; take any GT with IoU >= best (so a
    match needs IoU >= t and ties go to the later GT)."""
    m = -1
    for r in range(gn):
        j = order[r]
        if use_prox and not prox[base + j]:
            continue
        if gtm[r]:
            continue
        if m > -1 and not igs[m] and igs[r]:
            break
        v = iou[base + j]
        if v < best:
            continue
        best = v
        m = r
    return m


@njit(cache=True)
def _far_from_gt(prox, base, gn):
    """Proximity rule: a detection in proximity of no GT of the group (IoU2D <= threshold)."""
    for j in range(gn):
        if prox[base + j]:
            return False
    return True


@njit(cache=True, parallel=True)
def match_groups(
    g_gs,
    g_gn,
    g_ds,
    g_dn,
    g_is,
    g_prox,
    gt_ig,
    gt_depth,
    gt_zero_id,
    dt_depth,
    iou,
    prox,
    ranges,
    thresholds,
    zero_id_quirk,
    out_matched,
    out_ignored,
    out_npig,
):
    """Greedy COCO matching of every group, for each depth range (A) and IoU threshold (T).

    g_*: per group GT start / count, detection start / count, start in the flat iou / prox
    arrays, and whether the proximity rule applies. gt_zero_id marks GT whose annotation id is
    0: with zero_id_quirk such a match is stored as dtm = 0 and counts as unmatched, as in
    pycocotools. Writes out_matched / out_ignored (A, T, N) and out_npig (n_groups, A)."""
    n_ranges, n_thr = ranges.shape[0], thresholds.shape[0]
    for g in prange(g_gs.shape[0]):
        gs, gn, ds, dn, ib, use_prox = g_gs[g], g_gn[g], g_ds[g], g_dn[g], g_is[g], g_prox[g]
        order = np.empty(gn, dtype=np.int64)
        igs = np.empty(gn, dtype=np.bool_)
        gtm = np.empty(gn, dtype=np.bool_)
        for a in range(n_ranges):
            lo, hi = ranges[a, 0], ranges[a, 1]
            out_npig[g, a] = _partition_gt(gt_ig, gt_depth, gs, gn, lo, hi, order, igs)
            for t in range(n_thr):
                gtm[:] = False
                best0 = min(thresholds[t], 1.0 - 1e-10)
                for d in range(dn):
                    base = ib + d * gn
                    m = _best_gt(iou, prox, use_prox, base, gn, order, igs, gtm, best0)
                    matched, ignored = False, False
                    if m > -1:
                        gtm[m] = True
                        ignored = igs[m]
                        matched = not (zero_id_quirk and gt_zero_id[gs + order[m]])
                    depth = dt_depth[ds + d]
                    if not matched and (depth < lo or depth > hi):
                        ignored = True
                    if use_prox and gn > 0 and _far_from_gt(prox, base, gn):
                        ignored = True
                    out_matched[a, t, ds + d] = matched
                    out_ignored[a, t, ds + d] = ignored


def _category_order(evals: GroupEvals, cat_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Detection order for accumulation and each category's [start, end) in it.

    Within a category, COCOeval concatenates the per-image lists in order and then mergesorts
    by -score: a stable sort by (category, -score, position) is the same order."""
    cat_index = np.searchsorted(cat_ids, evals.dt_cat)  # (N,)
    order = np.lexsort((np.arange(evals.dt_cat.size), -evals.dt_score, cat_index))  # (N,)
    bounds = np.searchsorted(cat_index[order], np.arange(cat_ids.size + 1))  # (K + 1,)
    return order, bounds


def _precision_at_recalls(tp: np.ndarray, fp: np.ndarray, npig: int, rec_thrs: np.ndarray):
    """COCO precision at each recall threshold (T, R) and final recall (T,) for one category
    and range from cumulative TP / FP counts (T, n)."""
    n_thr, n = tp.shape
    rc = tp / npig  # (T, n)
    pr = tp / (fp + tp + EPS)  # (T, n)
    pr = np.maximum.accumulate(pr[:, ::-1], axis=1)[:, ::-1] if n else pr  # non-increasing from the right
    q = np.zeros((n_thr, rec_thrs.size))  # (T, R)
    for t in range(n_thr):
        inds = np.searchsorted(rc[t], rec_thrs, side="left")  # (R,)
        ok = inds < n
        q[t, ok] = pr[t, inds[ok]]
    recall = rc[:, -1] if n else np.zeros(n_thr)
    return q, recall


def accumulate(evals: GroupEvals, cat_ids: np.ndarray, rec_thrs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COCO precision (T, R, K, A) and recall (T, K, A) at maxDet = the evaluated maxDets.

    -1 marks a category with no group or no non-ignored GT (absent), as in pycocotools."""
    n_ranges, n_thr = evals.dt_matched.shape[:2]
    k_count = cat_ids.size
    precision = -np.ones((n_thr, rec_thrs.size, k_count, n_ranges))
    recall = -np.ones((n_thr, k_count, n_ranges))
    has_group = np.isin(cat_ids, evals.group_cat)  # (K,)
    npig = np.zeros((k_count, n_ranges), dtype=np.int64)  # (K, A)
    np.add.at(npig, np.searchsorted(cat_ids, evals.group_cat), evals.group_npig)
    order, bounds = _category_order(evals, cat_ids)
    tps = evals.dt_matched & ~evals.dt_ignored  # (A, T, N)
    fps = ~evals.dt_matched & ~evals.dt_ignored  # (A, T, N)
    for k in range(k_count):
        rows = order[bounds[k] : bounds[k + 1]]
        for a in range(n_ranges):
            if not has_group[k] or npig[k, a] == 0:
                continue
            tp = np.cumsum(tps[a][:, rows], axis=1, dtype=np.float64)  # (T, n)
            fp = np.cumsum(fps[a][:, rows], axis=1, dtype=np.float64)  # (T, n)
            precision[:, :, k, a], recall[:, k, a] = _precision_at_recalls(tp, fp, int(npig[k, a]), rec_thrs)
    return precision, recall


def mean_precision(precision: np.ndarray) -> float:
    """Mean of the entries > -1 (COCO summarize), NaN when there are none."""
    valid = precision[precision > -1]
    return float(np.mean(valid)) if valid.size else float("nan")

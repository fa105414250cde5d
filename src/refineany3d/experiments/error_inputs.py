"""How much of the detector's depth error each candidate refiner input can explain (stage ceilings;
issue 12, item 5's numeric inputs), fitted on val, scored on test.

Issue 12 asks the decision CNN to read the object's category and log(dims / prior) besides the
camera and the scene. Before training another model on them, this measures what they could bring
at best to a linear reader: per sub-dataset, the target is the correction each matched detector
box needs, y = log(d_gt / d), and each input set is fitted on VAL by least squares and scored on
TEST as an out-of-sample R^2 (1 - SSE / SS around the val mean) and as the median |residual|
against the median |y - val mean|:

* category       one offset per category (shrunk toward the sub-dataset's mean by SHRINK objects)
* dims_prior     log(dims / prior) (w, h, l), prior = the category's median GT dims on val
                 (0 for a category that val does not have)
* category+dims  both
* box2d          the detector's own 2D box against its 3D box's projection (clipped to the image):
                 log width and height ratios and their IoU (0, 0, 0 when nothing projects)
* scene          the calibrated scene fusion's own log move, log(d_fused / d) (0 where it holds)
* scene+all      the scene move with the category, dims and 2D-box inputs

The scene row is the yardstick: it is the input the scene-aware models already read.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..geometry.iou import iou_2d
from ..geometry.project import truncated_envelope
from ..io.omni3d import annotation_box, prediction_box
from .common import TestSet
from .scene_fusion import split_objects, xyxy

SHRINK = 5.0  # pseudo-objects pulling a category's offset toward its sub-dataset's mean
RIDGE = 1e-6  # keeps the normal equations solvable when a column is constant
INPUT_SETS = {  # each input set's column groups, in design-matrix order
    "category": ("category",),
    "dims_prior": ("dims",),
    "category+dims": ("category", "dims"),
    "box2d": ("box2d",),
    "scene": ("scene",),
    "scene+all": ("category", "dims", "box2d", "scene"),
}


def error_table(test: TestSet, preds: list[dict], gts: Sequence[dict | None], fused: list[dict]) -> dict[str, dict]:
    """Per sub-dataset, the matched predictions' y (N,), category names (N,), log dims (N, 3), GT
    log dims (N, 3), 2D-box features (N, 3; box2d_features) and the scene fusion's log move (N,)."""
    out = {}
    for name, idx in split_objects(test, preds, list(gts)).items():
        m = [i for i in idx if gts[i] is not None]
        if not m:
            continue
        pb = [prediction_box(preds[i]) for i in m]
        out[name] = {
            "y": np.log([annotation_box(gts[i]).depth / b.depth for i, b in zip(m, pb)]),
            "category": np.array([str(preds[i].get("category_name", preds[i].get("category_id"))) for i in m]),
            "log_dims": np.log([b.dims for b in pb]).reshape(-1, 3),
            "gt_log_dims": np.log([annotation_box(gts[i]).dims for i in m]).reshape(-1, 3),
            "box2d": np.array([box2d_features(test, preds[i], b) for i, b in zip(m, pb)]).reshape(-1, 3),
            "scene": np.log([prediction_box(fused[i]).depth / b.depth for i, b in zip(m, pb)]),
        }
    return out


def box2d_features(test: TestSet, pred: dict, box) -> list[float]:
    """log(w_proj / w_2d), log(h_proj / h_2d) and IoU of the prediction's projected 3D box (clipped
    to the image) with its own 2D box; zeros when either is empty."""
    env = truncated_envelope(box, test.camera(int(pred["image_id"])))
    b2 = xyxy(pred)
    if env is None or min(env[2] - env[0], env[3] - env[1], b2[2] - b2[0], b2[3] - b2[1]) <= 0:
        return [0.0, 0.0, 0.0]
    ratio = np.log([(env[2] - env[0]) / (b2[2] - b2[0]), (env[3] - env[1]) / (b2[3] - b2[1])])
    return [float(ratio[0]), float(ratio[1]), float(iou_2d(env[None], b2[None])[0, 0])]


def category_offsets(y: np.ndarray, cats: np.ndarray) -> dict[str, float]:
    """Each category's mean of y, shrunk toward the overall mean by SHRINK pseudo-objects."""
    mu = float(y.mean())
    return {c: mu + float((y[cats == c] - mu).sum()) / (np.sum(cats == c) + SHRINK) for c in np.unique(cats)}


def category_priors(t: dict) -> dict[str, np.ndarray]:
    """The median GT log dims (3,) of each category."""
    return {c: np.median(t["gt_log_dims"][t["category"] == c], axis=0) for c in np.unique(t["category"])}


def design(t: dict, which: str, offsets: dict[str, float], priors: dict[str, np.ndarray]) -> np.ndarray:
    """(N, 1 + k) the intercept and the input set's columns for the table t."""
    n = len(t["y"])
    mu = float(np.mean(list(offsets.values()))) if offsets else 0.0
    cols, groups = [np.ones(n)], INPUT_SETS[which]
    if "category" in groups:
        cols.append(np.array([offsets.get(c, mu) for c in t["category"]]))
    if "dims" in groups:
        prior = np.stack([priors.get(c, ld) for c, ld in zip(t["category"], t["log_dims"])])  # (N, 3)
        cols += list((t["log_dims"] - prior).T)
    if "box2d" in groups:
        cols += list(t["box2d"].T)
    if "scene" in groups:
        cols.append(t["scene"])
    return np.stack(cols, axis=1)


def fit_score(val: dict, test: dict, which: str) -> dict:
    """Least squares on val, out-of-sample R^2 and median |residual| on test."""
    offsets, priors = category_offsets(val["y"], val["category"]), category_priors(val)
    Xv, Xt = design(val, which, offsets, priors), design(test, which, offsets, priors)
    beta = np.linalg.solve(Xv.T @ Xv + RIDGE * np.eye(Xv.shape[1]), Xv.T @ val["y"])
    res, base = test["y"] - Xt @ beta, test["y"] - val["y"].mean()
    return {
        "r2_test": round(float(1.0 - np.sum(res**2) / np.sum(base**2)), 4),
        "median_abs_test": round(float(np.median(np.abs(res))), 4),
    }


def input_information(val: dict[str, dict], test: dict[str, dict]) -> dict:
    """Per sub-dataset in both splits: each INPUT_SETS row fitted on val, scored on test."""
    out = {}
    for name in sorted(set(val) & set(test)):
        v, t = val[name], test[name]
        if len(v["y"]) < 10 or len(t["y"]) < 10:
            continue
        base = float(np.median(np.abs(t["y"] - v["y"].mean())))
        rows = {which: fit_score(v, t, which) for which in INPUT_SETS}
        out[name] = {"n_val": len(v["y"]), "n_test": len(t["y"]), "median_abs_test_none": round(base, 4), **rows}
    return out


__all__ = ["INPUT_SETS", "error_table", "input_information"]

"""Experiment (d), the oracle study (paper App. "Oracle Study Details", Table "oracle"): replace
one attribute of each matched detector prediction by its GT value, or its depth by the
auto-labeler's depth, and re-evaluate AP3D (scores untouched, so the ranking is unchanged;
unmatched predictions are kept as they are).

* oracle dims  - [w, h, l] := GT;   oracle rotation - R := GT R (yaw, and the tilt);
* oracle depth - the centre moved along the prediction's OWN camera ray to the GT depth (the
  projected box stays where it was): the ceiling of any depth-only refiner;
* autolabel depth ("foundation depth") - the auto-labeler's recipe on the prediction: surface
  depth = the degraded depth map's low percentile over the prediction's 2D box centre region,
  plus the surface-to-centre offset of the prediction's dims and rotation along its ray;
* oracle dims + rotation, and all three (the GT box at the detector's ray) for scale.
Matching: by `ann_id` (the GT 2D box each prediction was made from), else greedy 3D IoU >=
experiments.oracle_match_iou. Output: metrics/oracle.json.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..autolabel.lift import surface_depth, surface_offset
from ..geometry.box import Box3D
from ..io.atomic import atomic_write_json
from ..io.omni3d import annotation_box, prediction_box
from .closed_set import load_predictions
from .common import TestSet, ap3d, matched_gt, with_box

PAPER = {
    "baseline": 36.00,
    "oracle_dims": 35.91,
    "oracle_rotation": 36.22,
    "autolabel_depth": 32.54,
    "oracle_depth": 65.92,
    "source": "paper App. Table oracle (Cube R-CNN on Omni3D; rotation = angle; "
    "autolabel depth = MoGe2 foundation depth)",
}


def replace(box: Box3D, gt: Box3D, what: str) -> Box3D:
    """The prediction box with the named attributes taken from the GT box."""
    what = "dims_rotation_depth" if what == "all" else what
    dims = gt.dims if "dims" in what else box.dims
    R = gt.R if "rotation" in what else box.R
    out = Box3D(box.center, dims, R)
    return out.with_depth(gt.depth) if "depth" in what else out


def autolabel_depth(pred: dict, box: Box3D, depth: np.ndarray, al_cfg) -> float | None:
    """The auto-labeler's centre depth for this prediction (None when its region has no depth)."""
    x, y, w, h = (float(v) for v in pred["bbox"])
    z_s, n, _ = surface_depth(depth, np.array([x, y, x + w, y + h]), al_cfg.inner_fraction, al_cfg.surface_percentile)
    if not n or not np.isfinite(z_s):
        return None
    ray = box.center / np.linalg.norm(box.center)
    return float((z_s / ray[2] + surface_offset(box.dims, box.R, ray)) * ray[2])


def foundation_variant(test: TestSet, preds: list[dict], gts, al_cfg) -> tuple[list[dict], dict]:
    """Predictions with the auto-labeler's depth (matched ones only, as the other variants)."""
    from ..autolabel.run import image_depth

    out, cache, missing = [], {}, 0
    for p, g in zip(preds, gts):
        box = prediction_box(p)
        if g is None:
            out.append(p)
            continue
        image_id = int(p["image_id"])
        if image_id not in cache:
            cache.clear()  # one image's depth map at a time (predictions are grouped by image)
            cache[image_id] = image_depth(test.images[image_id], test.image_root, al_cfg)[0]
        d = autolabel_depth(p, box, cache[image_id], al_cfg)
        missing += d is None
        out.append(p if d is None else with_box(p, box.with_depth(d)))
    return out, {"no_depth_in_region": missing}


VARIANTS = ("oracle_dims", "oracle_rotation", "oracle_dims_rotation", "oracle_depth", "oracle_all")


def run_oracle(cfg, al_cfg, det_dir: str | Path, metrics_dir: str | Path) -> dict:
    from ..detector.train import expand_globs

    test = TestSet.load(expand_globs(cfg.test), cfg.image_root)
    preds = load_predictions(test, Path(det_dir))
    preds.sort(key=lambda p: int(p["image_id"]))
    gts = matched_gt(test, preds, cfg.oracle_match_iou)
    base = ap3d(test, preds, cfg.groups)
    rows = {
        "baseline": {"AP3D": base["overall"]["AP3D"], "per_dataset": base["per_dataset"], "overall": base["overall"]}
    }
    for v in VARIANTS:
        what = v.replace("oracle_", "")
        p = [
            pr if g is None else with_box(pr, replace(prediction_box(pr), annotation_box(g), what))
            for pr, g in zip(preds, gts)
        ]
        rows[v] = summary_row(ap3d(test, p, cfg.groups), base)
    fp, info = foundation_variant(test, preds, gts, al_cfg)
    rows["autolabel_depth"] = {**summary_row(ap3d(test, fp, cfg.groups), base), **info}
    record = {
        "experiment": "oracle",
        "predictions": len(preds),
        "matched": sum(g is not None for g in gts),
        "matching": "ann_id (the GT 2D box the prediction was made from), else greedy 3D IoU "
        f">= {cfg.oracle_match_iou}",
        "depth_source": al_cfg.depth_source,
        "rows": rows,
        "paper": PAPER,
    }
    atomic_write_json(Path(metrics_dir) / "oracle.json", record, indent=1)
    return record


def summary_row(res: dict, base: dict) -> dict:
    a, b = res["overall"]["AP3D"], base["overall"]["AP3D"]
    return {
        "AP3D": a,
        "delta": None if a is None or b is None else round(a - b, 2),
        "per_dataset": res["per_dataset"],
        "overall": res["overall"],
    }


__all__ = ["PAPER", "VARIANTS", "autolabel_depth", "replace", "run_oracle"]

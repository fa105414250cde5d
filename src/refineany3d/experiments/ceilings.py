"""Ceilings of post-hoc depth refinement on the detector's boxes (stage ceilings; issue 12, item 1).

Geometry only, no model: what AP3D each kind of depth-only refiner could reach at best, on val
and test, so that each backend's gain can be read as a share of its headroom.

* (a) gt_depth_on_ray: the GT depth put on each matched detector box's own ray (dims, yaw,
  lateral error kept): the ceiling of ANY depth-only refiner;
* (b) perfect_visual_judge: the depth on that ray at which the detector's box (its dims and yaw)
  projects onto the GT box's projected envelope (2D IoU fit, refine.backends.geometric.fit_depth):
  what a flawless reader of the wireframe crop would answer;
* (c) shrunk_visual_judge: (b)'s move scaled by w = Cov(log d*/d, v) / Var(v) fitted on val
  (v = log d_vis / d): the best image-only move when the dims error is invisible;
* (d) scene_fusion: the calibrated scene-fusion backend (ground plane from the detector's boxes);
  (d') scene_fusion_oracle_plane: the same fusion with each image's plane fitted to its GT boxes;
* the detector's errors as a refiner meets them: corr(log depth ratio, log size ratio), and the
  yaw error median raw, folded by 180 degrees (front / back) and by 90 degrees (square footprint);
* input_information: how much of the depth error the category, log(dims / prior), the 2D box
  against the projection and the scene fusion's move explain, fitted on val and scored on test
  (experiments.error_inputs).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..geometry.box import yaw_of
from ..geometry.project import truncated_envelope
from ..io.omni3d import annotation_box, prediction_box
from ..refine.backends.geometric import fit_depth
from ..refine.fusion import FusionModel
from .common import TestSet, ap3d, evaluated_only, matched_gt, with_box
from .error_inputs import error_table, input_information
from .scene_fusion import fused_predictions, split_objects


def gt_depth_on_ray(preds: list[dict], gts) -> list[dict]:
    return [
        p if g is None else with_box(p, prediction_box(p).with_depth(annotation_box(g).depth))
        for p, g in zip(preds, gts)
    ]


def visual_depths(test: TestSet, preds: list[dict], gts) -> np.ndarray:
    """(N,) d_vis of each matched prediction (NaN when unmatched or the GT does not project)."""
    out = np.full(len(preds), np.nan)
    for i, (p, g) in enumerate(zip(preds, gts)):
        if g is None:
            continue
        cam = test.camera(int(p["image_id"]))
        env = truncated_envelope(annotation_box(g), cam)
        if env is not None and env[2] - env[0] > 1 and env[3] - env[1] > 1:
            out[i] = fit_depth(prediction_box(p), cam.K, env, (cam.width, cam.height))
    return out


def moved(preds: list[dict], depths: np.ndarray, w: float = 1.0) -> list[dict]:
    """Predictions moved to d * (d_vis / d)^w where d_vis is known."""
    out = []
    for p, dv in zip(preds, depths):
        b = prediction_box(p)
        out.append(p if not np.isfinite(dv) else with_box(p, b.with_depth(b.depth * (dv / b.depth) ** w)))
    return out


def best_w(preds: list[dict], gts, depths: np.ndarray) -> float:
    idx = [i for i, g in enumerate(gts) if g is not None and np.isfinite(depths[i])]
    d = np.array([prediction_box(preds[i]).depth for i in idx])
    t = np.log(np.array([annotation_box(gts[i]).depth for i in idx]) / d)
    v = np.log(depths[idx] / d)
    return float(np.cov(t, v)[0, 1] / np.var(v, ddof=1)) if len(idx) > 2 else 1.0


SQUARE_TOL = 2 * np.log(1.1)  # both readings fit the dims alike (w and l within 10 % each way): a near-square footprint


def fold_deg(x: np.ndarray, period: float) -> np.ndarray:
    """|x| wrapped into [0, period / 2], in degrees."""
    return np.degrees(np.abs((x + period / 2) % period - period / 2))


def box_yaw_error(dy: np.ndarray, pred_wl: np.ndarray, gt_wl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The yaw error of the box itself (deg), with the cuboid's symmetries removed, and whether the
    prediction reads as its 90-degree twin. A cuboid turned by 180 degrees is the same box, and one
    turned by 90 degrees with w and l swapped is too: so the prediction is read both ways, and the
    reading whose (w, l) match the GT's is kept; where both match within 10 % (a near-square
    footprint) the smaller yaw error. pred_wl, gt_wl: (N, 2) = (w, l)."""
    straight = np.abs(np.log(pred_wl / gt_wl)).sum(1)  # (N,) dims mismatch, read as given
    swapped = np.abs(np.log(pred_wl[:, ::-1] / gt_wl)).sum(1)  # (N,) read as the 90-degree twin
    e0, e90 = fold_deg(dy, np.pi), fold_deg(dy + np.pi / 2, np.pi)  # (N,) each
    tie = np.abs(straight - swapped) < SQUARE_TOL
    twin = np.where(tie, e90 < e0, swapped < straight)
    return np.where(twin, e90, e0), twin


def yaw_stats(dy: np.ndarray, pb, gb) -> dict:
    """Raw yaw error and how much of it the box's own symmetry explains (issue 12): a heading off by
    180 degrees, or by 90 with w and l swapped, draws the same wireframe, so no refiner sees it."""
    wl = lambda boxes: np.array([[b.dims[0], b.dims[2]] for b in boxes])  # noqa: E731  (N, 2)
    box_err, twin = box_yaw_error(dy, wl(pb), wl(gb))
    raw = fold_deg(dy, 2 * np.pi)
    return {
        "yaw_err_median_deg": round(float(np.median(raw)), 2),
        "yaw_err_median_mod180_deg": round(float(np.median(fold_deg(dy, np.pi))), 2),
        "yaw_err_median_mod90_deg": round(float(np.median(fold_deg(dy, np.pi / 2))), 2),
        "yaw_err_over_90deg_pct": round(100 * float(np.mean(raw > 90)), 1),
        "yaw_err_median_box_deg": round(float(np.median(box_err)), 2),
        "yaw_over_30deg_symmetric_pct": round(100 * float(np.mean((raw > 30) & (box_err <= 30))), 1),
        "yaw_over_30deg_real_pct": round(100 * float(np.mean(box_err > 30)), 1),
        "yaw_read_as_90deg_twin_pct": round(100 * float(np.mean(twin)), 1),
    }


def error_stats(test: TestSet, preds: list[dict], gts) -> dict:
    """Per sub-dataset: corr(depth error, size error), yaw errors raw / mod 180 / mod 90 / with the
    box's symmetries removed (deg)."""
    out = {}
    for name, idx in split_objects(test, preds, gts).items():
        m = [i for i in idx if gts[i] is not None]
        if len(m) < 3:
            continue
        pb, gb = [prediction_box(preds[i]) for i in m], [annotation_box(gts[i]) for i in m]
        ed = np.log([p.depth / g.depth for p, g in zip(pb, gb)])
        es = np.array([np.mean(np.log(p.dims / g.dims)) for p, g in zip(pb, gb)])
        dy = np.array([yaw_of(p.R) - yaw_of(g.R) for p, g in zip(pb, gb)])
        out[name] = {
            "n": len(m),
            "corr_depth_err_size_err": round(float(np.corrcoef(ed, es)[0, 1]), 3),
            "depth_log_err_rms": round(float(np.sqrt(np.mean(ed**2))), 4),
            "size_log_err_rms": round(float(np.sqrt(np.mean(es**2))), 4),
            **yaw_stats(dy, pb, gb),
        }
    return out


def oracle_plane_predictions(test: TestSet, preds: list[dict], model: FusionModel) -> list[dict]:
    """Fusion with each image's plane fitted to its GT boxes: the plane's own ceiling. The prior of
    each dataset is replaced, image by image, by that image's GT-fitted plane with tiny sds."""
    from dataclasses import replace

    from ..refine.scene import GroundPrior, fit_ground
    from .scene_fusion import GT_REL_SD, WIDE

    out = list(preds)
    by: dict[int, list[int]] = {}
    for i, p in enumerate(preds):
        by.setdefault(int(p["image_id"]), []).append(i)
    for image_id, rows in by.items():
        ds = test.datasets[test.owner[image_id]]
        boxes = [annotation_box(a) for a in ds.annotations if int(a["image_id"]) == image_id and annotation_box(a)]
        cal = model.for_dataset(test.name_of(test.owner[image_id]))
        if cal is None or len(boxes) < 2:
            continue
        f = fit_ground(boxes, WIDE, GT_REL_SD)
        exact = GroundPrior(f.height, 1e-4, f.pitch, 1e-5, 1e-5, 10.0)
        one = FusionModel({"x": replace(cal, prior=exact, margin=0.0)}, "x")
        sub, _ = fused_predictions(test, [preds[i] for i in rows], one)
        for i, p in zip(rows, sub):
            out[i] = p
    return out


def ceilings_of(
    test: TestSet, preds: list[dict], groups: dict, model: FusionModel | None, w: float
) -> tuple[dict, dict]:
    """The split's ceiling rows and error statistics, and its error table (error_inputs.error_table)."""
    gts = evaluated_only(preds, matched_gt(test, preds))
    dv = visual_depths(test, preds, gts)
    rows = {
        "detector": ap3d(test, preds, groups),
        "a_gt_depth_on_ray": ap3d(test, gt_depth_on_ray(preds, gts), groups),
        "b_perfect_visual_judge": ap3d(test, moved(preds, dv), groups),
        "c_shrunk_visual_judge": ap3d(test, moved(preds, dv, w), groups),
    }
    fused = preds if model is None else fused_predictions(test, preds, model)[0]
    if model is not None:
        rows["d_scene_fusion"] = ap3d(test, fused, groups)
        rows["d_scene_fusion_oracle_plane"] = ap3d(test, oracle_plane_predictions(test, preds, model), groups)
    compact = {
        k: {"AP3D": v["overall"]["AP3D"], "per_dataset": {n: r["AP3D"] for n, r in v["per_dataset"].items()}}
        for k, v in rows.items()
    }
    out = {"rows": compact, "errors": error_stats(test, preds, gts), "w": round(w, 4), "n_predictions": len(preds)}
    return out, error_table(test, preds, gts, fused)


def run_ceilings(
    val_files: Sequence[Path],
    test_files: Sequence[Path],
    image_root,
    det_dir,
    groups: dict,
    fusion_path: str | Path | None,
) -> dict:
    """Both splits; w is fitted on val and applied to both."""
    from .closed_set import load_predictions

    t0 = time.perf_counter()
    model = FusionModel.load(fusion_path) if fusion_path and Path(fusion_path).is_file() else None
    val = TestSet.load(val_files, image_root)
    vpreds = load_predictions(val, Path(det_dir))
    vgts = evaluated_only(vpreds, matched_gt(val, vpreds))
    w = best_w(vpreds, vgts, visual_depths(val, vpreds, vgts))
    out: dict = {"experiment": "ceilings", "w_from": "val"}
    out["val"], vtable = ceilings_of(val, vpreds, groups, model, w)
    test = TestSet.load(test_files, image_root)
    out["test"], ttable = ceilings_of(test, load_predictions(test, Path(det_dir)), groups, model, w)
    out["input_information"] = {"fit_on": "val", "scored_on": "test", **input_information(vtable, ttable)}
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


__all__ = ["run_ceilings"]

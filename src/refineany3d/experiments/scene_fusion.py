"""Calibrate the scene-fusion backend (stage calibrate_fusion) and measure the ceilings (stage ceilings).

calibrate_fusion (issue 12, items 3, 4, 6): per sub-dataset,
* the ground PRIOR (camera height, pitch, roll) from the TRAIN split's GT boxes: a plane fitted
  per image (refine.scene.fit_ground on GT boxes), then the median and robust sd over images;
  datasets with no training images use params `scene.priors` (KITTI: 1.65 m);
* on VAL (the detector's val predictions against val GT): the detector's relative depth sd and
  tilt sd, each ground opinion's bias and floor (moment matching of the robust spread), the
  detector-score scale, then `shrink` and `margin` chosen by val AP3D on a grid; a dataset whose
  best configuration's paired-bootstrap lower bound of val ΔAP3D is < 0 gets margin = never.
  Every configuration tried is counted. The test split is never read. A dataset with a prior
  but no val predictions (KITTI by default) is written with margin = never: do no harm until a
  user calibrates on their own val split.

ceilings (item 1): AP3D on val and test after (a) the GT depth on each detector box's own ray;
(b) a perfect visual judge: the depth on that ray at which the detector's box projects onto the
GT box's projected envelope (what a wireframe crop could show at best); (c) that move shrunk by
the val-optimal w = Cov(log d*/d, v) / Var(v); (d) fusion with the ground plane fitted from the
detector's boxes (the calibrated backend), and (d') from the GT boxes (an oracle plane); plus
the detector's corr(depth error, dims error) and its yaw error with and without the symmetric
folds (a square table rotated by 90 degrees draws the same wireframe).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..geometry.box import Box3D
from ..io.omni3d import annotation_box, load_omni3d, prediction_box
from ..refine.fusion import NEVER, DatasetFusion, FusionModel, image_hints, target_depths
from ..refine.scene import GroundPrior, angles_of, down_axis, fit_ground
from .common import TestSet, ap3d, evaluated_only, matched_gt, never_move_unless_val_gain, with_box

MAD = 1.4826
WIDE = GroundPrior(1.0, 10.0, 0.0, 1.0, 0.5, 0.02)  # near-flat prior for fitting planes to GT boxes
GT_REL_SD = 0.002


def robust_sd(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(MAD * np.median(np.abs(x - np.median(x)))) if x.size else float("nan")


# ---------------------------------------------------------------- the prior from train GT


def gt_boxes_of(ds, image_id: int, by_image: dict) -> tuple[list[Box3D], list[np.ndarray]]:
    anns = [a for a in by_image.get(image_id, []) if annotation_box(a) is not None]
    return [annotation_box(a) for a in anns], [np.asarray(a.get("bbox2D_tight") or a["bbox2D_proj"]) for a in anns]


def gt_planes(ds) -> list[tuple[int, float, float, float]]:
    """(image id, pitch, roll, height) of the plane fitted to each image's GT boxes (>= 2 boxes)."""
    by = ds.annotations_by_image()
    out = []
    for im in ds.images:
        boxes, _ = gt_boxes_of(ds, int(im["id"]), by)
        if len(boxes) >= 2:
            f = fit_ground(boxes, WIDE, GT_REL_SD)
            out.append((int(im["id"]), f.pitch, f.roll, f.height))
    return out


def prior_from_planes(planes: list[tuple[int, float, float, float]]) -> GroundPrior:
    a = np.array([p[1:] for p in planes])  # (N, 3) pitch, roll, height
    return GroundPrior(
        float(np.median(a[:, 2])),
        max(robust_sd(a[:, 2]), 0.01),
        float(np.median(a[:, 0])),
        max(robust_sd(a[:, 0]), 0.002),
        max(robust_sd(a[:, 1]), 0.002),
    )


def train_priors(train_files: Sequence[Path], fixed: dict[str, dict]) -> dict[str, GroundPrior]:
    """Per dataset name: the prior fitted on its train GT, else the fixed one from params."""
    out = {name: GroundPrior(**p) for name, p in fixed.items()}
    for f in train_files:
        ds = load_omni3d(f)
        planes = gt_planes(ds)
        if len(planes) >= 5:
            out[str(ds.info.get("name", Path(f).stem))] = prior_from_planes(planes)
    return out


# ---------------------------------------------------------------- per-object val statistics


def split_objects(test: TestSet, preds: list[dict], gts: list[dict | None]) -> dict[str, list[int]]:
    """Indices of the predictions of each sub-dataset."""
    out: dict[str, list[int]] = {}
    for i, p in enumerate(preds):
        out.setdefault(test.name_of(test.owner[int(p["image_id"])]), []).append(i)
    return out


def by_image(idx: list[int], preds: list[dict]) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for i in idx:
        out.setdefault(int(preds[i]["image_id"]), []).append(i)
    return out


def all_hints(test: TestSet, preds: list[dict], idx: list[int], cal: DatasetFusion) -> dict[int, object]:
    """Leave-one-out ground hints of the given predictions, image by image."""
    out = {}
    for image_id, rows in by_image(idx, preds).items():
        cam = test.camera(image_id)
        hints = image_hints(
            cal,
            [prediction_box(preds[i]) for i in rows],
            [xyxy(preds[i]) for i in rows],
            cam.K,
            (cam.width, cam.height),
        )
        out.update(zip(rows, hints))
    return out


def xyxy(pred: dict) -> np.ndarray:
    x, y, w, h = (float(v) for v in pred["bbox"])
    return np.array([x, y, x + w, y + h])


def tilt_sd(test: TestSet, preds: list[dict], idx: list[int]) -> float:
    """Robust sd of the detector boxes' pitch (from their up axes) around the GT plane's pitch."""
    planes = {}
    errs = []
    for image_id, rows in by_image(idx, preds).items():
        ds = test.datasets[test.owner[image_id]]
        if image_id not in planes:
            boxes = [
                annotation_box(a)
                for a in ds.annotations
                if int(a["image_id"]) == image_id and annotation_box(a) is not None
            ]
            planes[image_id] = fit_ground(boxes, WIDE, GT_REL_SD).pitch if len(boxes) >= 2 else None
        if planes[image_id] is not None:
            errs += [angles_of(down_axis(prediction_box(preds[i])))[0] - planes[image_id] for i in rows]
    return max(robust_sd(np.array(errs)), 0.005) if errs else 0.05


def calibrate_dataset(
    test: TestSet, preds: list[dict], gts: list[dict | None], idx: list[int], prior: GroundPrior
) -> tuple[DatasetFusion, dict]:
    """Moment-matched sds and biases of one sub-dataset on val (no margin, shrink 1)."""
    m = [i for i in idx if gts[i] is not None]
    d = np.array([prediction_box(preds[i]).depth for i in m])
    z = np.array([annotation_box(gts[i]).depth for i in m])
    e = np.log(d / z)
    rel = max(robust_sd(e), 0.005)
    b = -np.log(np.clip([float(preds[i]["score"]) for i in m], 1e-9, 1 - 1e-9))
    det_scale = float(np.median(np.abs(e - np.median(e)) / (np.sqrt(2) * b)) / 0.6745) if m else 1.0
    prior = GroundPrior(
        prior.height, prior.height_sd, prior.pitch, prior.pitch_sd, prior.roll_sd, tilt_sd(test, preds, idx)
    )
    cal = DatasetFusion(prior, det_scale=det_scale, det_floor=0.005, rel_sd=rel)
    hints = all_hints(test, preds, m, cal)
    stats = {
        "n_matched": len(m),
        "det_rel_sd": round(rel, 4),
        "det_scale": round(det_scale, 4),
        "tilt_sd_deg": round(float(np.degrees(prior.tilt_sd)), 3),
    }
    for name in ("row", "center"):
        pairs = [
            (getattr(hints[i], name), getattr(hints[i], f"{name}_sd"), zz, preds[i].get("category_name", ""))
            for i, zz in zip(m, z)
            if hints.get(i) is not None and getattr(hints[i], name) is not None
        ]
        if len(pairs) < 10:
            setattr(cal, f"use_{name}", False)
            stats[name] = {"n": len(pairs)}
            continue
        r = np.array([np.log(g / zz) for g, _, zz, _ in pairs])
        sd = np.array([s for _, s, _, _ in pairs])
        bias = float(np.median(r))
        by_cat = category_biases(r, [c for *_, c in pairs], bias)
        resid = r - np.array([by_cat.get(c, bias) for *_, c in pairs])
        spread = robust_sd(resid)
        floor = float(np.sqrt(max(spread**2 - np.median(sd) ** 2, 0.01**2)))
        setattr(cal, f"{name}_bias", bias)
        setattr(cal, f"{name}_bias_by_category", by_cat)
        setattr(cal, f"{name}_floor", floor)
        stats[name] = {
            "n": len(pairs),
            "bias": round(bias, 4),
            "robust_sd": round(spread, 4),
            "median_fit_sd": round(float(np.median(sd)), 4),
            "floor": round(floor, 4),
            "coverage": round(len(pairs) / max(len(m), 1), 3),
        }
    return cal, stats


def category_biases(r: np.ndarray, cats: list[str], overall: float, prior_count: float = 20.0) -> dict[str, float]:
    """Median log ratio per category, shrunk towards the dataset's by its count (n / (n + 20))."""
    out = {}
    for c in sorted(set(cats)):
        x = r[[k for k, cc in enumerate(cats) if cc == c]]
        out[c] = float((len(x) * np.median(x) + prior_count * overall) / (len(x) + prior_count))
    return out


# ---------------------------------------------------------------- applying a calibration


def fused_predictions(test: TestSet, preds: list[dict], model: FusionModel) -> tuple[list[dict], list[bool]]:
    """Every prediction moved to its fused depth (or unchanged); and which ones moved."""
    out, moved = list(preds), [False] * len(preds)
    for image_id, rows in by_image(list(range(len(preds))), preds).items():
        cal = model.for_dataset(test.name_of(test.owner[image_id]))
        cam = test.camera(image_id)
        targets = target_depths(
            cal,
            [prediction_box(preds[i]) for i in rows],
            [xyxy(preds[i]) for i in rows],
            [float(preds[i]["score"]) for i in rows],
            cam.K,
            (cam.width, cam.height),
            categories=[preds[i].get("category_name", "") for i in rows],
        )
        for i, t in zip(rows, targets):
            if t is not None:
                out[i] = with_box(preds[i], prediction_box(preds[i]).with_depth(t))
                moved[i] = True
    return out, moved


def calibrate_fusion(
    val_files: Sequence[Path],
    train_files: Sequence[Path],
    image_root,
    det_dir,
    groups: dict,
    fixed_priors: dict[str, dict],
    shrinks: Sequence[float],
    margins: Sequence[float],
    n_boot: int,
    seed: int,
    default: str | None = None,
    suffix: str = "",
) -> tuple[FusionModel, dict]:
    """The calibrate_fusion stage's work; returns the model and a metrics record. The boxes to
    refine are `<val stem><suffix>.json` in det_dir: the detector's (suffix "") or the
    auto-labeler's (data/autolabels, suffix "_results"), each source calibrated on its own."""
    from .closed_set import load_predictions

    t0 = time.perf_counter()
    priors = train_priors(train_files, fixed_priors)
    val = TestSet.load(val_files, image_root)
    preds = load_predictions(val, Path(det_dir), suffix)
    gts = evaluated_only(preds, matched_gt(val, preds))
    model = FusionModel({}, default, {})
    stats: dict = {"datasets": {}}
    for name, idx in split_objects(val, preds, gts).items():
        if name not in priors:
            stats["datasets"][name] = {"skipped": "no ground prior (no train GT, none in params scene.priors)"}
            continue
        model.datasets[name], stats["datasets"][name] = calibrate_dataset(val, preds, gts, idx, priors[name])
    for name, p in priors.items():
        if name not in model.datasets:  # a params prior with no val data to calibrate on: never moves
            model.datasets[name] = DatasetFusion(p, margin=NEVER)
            stats["datasets"].setdefault(name, {"never_move": "no val predictions to calibrate on (prior only)"})
    base = ap3d(val, preds, groups)
    grid = select_configuration(val, preds, model, groups, shrinks, margins, base)
    for name, choice in grid["chosen"].items():
        model.datasets[name].shrink, model.datasets[name].margin = choice["shrink"], choice["margin"]
    after, _ = fused_predictions(val, preds, model)
    never_move_unless_val_gain(val, preds, after, grid["chosen"], model.datasets, n_boot, seed)
    model.info = {
        "priors_from": [str(f) for f in train_files],
        "calibrated_on": [str(f) for f in val_files],
        "configurations_tried": grid["configurations_tried"],
        "note": "non-visual refiner: detector depth x ground plane (refineany3d.refine.fusion)",
    }
    final, _ = fused_predictions(val, preds, model)
    record = {
        "val_AP3D_detector": base["overall"],
        "val_AP3D_fusion": ap3d(val, final, groups)["overall"],
        "selection": grid,
        **stats,
        "priors": {k: vars(v) for k, v in priors.items()},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return model, record


def select_configuration(val: TestSet, preds, model: FusionModel, groups, shrinks, margins, base: dict) -> dict:
    """Val AP3D of every (shrink, margin) with all datasets at once; the best per dataset (ties:
    the larger margin, then the smaller shrink, i.e. the more cautious)."""
    scores = {}
    tuned = [model.datasets[n] for n in base["per_dataset"] if n in model.datasets]  # never a prior-only one
    for s in shrinks:
        for mg in margins:
            for cal in tuned:
                cal.shrink, cal.margin = s, mg
            after, _ = fused_predictions(val, preds, model)
            scores[(s, mg)] = ap3d(val, after, groups)["per_dataset"]
    chosen = {}
    for name in base["per_dataset"]:
        if name not in model.datasets:
            continue
        key = max(scores, key=lambda k: ((scores[k][name]["AP3D"] or -1), k[1], -k[0]))
        chosen[name] = {
            "shrink": key[0],
            "margin": key[1],
            "val_AP3D": scores[key][name]["AP3D"],
            "val_AP3D_detector": base["per_dataset"][name]["AP3D"],
        }
    return {
        "chosen": chosen,
        "configurations_tried": len(scores),
        "grid": [{"shrink": k[0], "margin": k[1], **{n: v["AP3D"] for n, v in r.items()}} for k, r in scores.items()],
    }


__all__ = ["calibrate_fusion", "fused_predictions", "train_priors"]

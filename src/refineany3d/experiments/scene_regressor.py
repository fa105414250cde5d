"""Train the scene regressor (stage train_regressor; refineany3d.refine.regressor).

* training set: the CROSS-FITTED detector boxes of the train split (stage crossfit) matched to
  their GT, features from refine.regressor.features (ground hints under the val-calibrated
  scene-fusion model), target log(d* / d) clipped to +-0.3;
* per sub-dataset ridge regression, the ridge strength chosen by val MSE, then (shrink, margin)
  by val AP3D (ties: the more cautious), and "never move" where the paired image-bootstrap lower
  bound of the val gain is below 0. The number of configurations tried is recorded. The test
  split is never read here.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..io.omni3d import annotation_box, prediction_box
from ..refine.fusion import NEVER, OK_BAND, FusionModel
from ..refine.regressor import FEATURES, DatasetRegressor, RegressorModel, image_features
from .common import TestSet, ap3d, evaluated_only, matched_gt, never_move_unless_val_gain, with_box
from .scene_fusion import by_image, xyxy

CLIP = 0.3


def feature_table(test: TestSet, preds: list[dict], fusion: FusionModel) -> tuple[np.ndarray, list[str]]:
    """(N, F) features of every prediction (NaN rows where the dataset has no calibration) and
    each one's dataset name."""
    X = np.full((len(preds), len(FEATURES)), np.nan)
    names = [""] * len(preds)
    for image_id, rows in by_image(list(range(len(preds))), preds).items():
        name = test.name_of(test.owner[image_id])
        cal = fusion.for_dataset(name)
        for i in rows:
            names[i] = name
        if cal is None:
            continue
        cam = test.camera(image_id)
        X[rows] = image_features(
            cal,
            [prediction_box(preds[i]) for i in rows],
            [xyxy(preds[i]) for i in rows],
            [float(preds[i]["score"]) for i in rows],
            cam.K,
            (cam.width, cam.height),
            [preds[i].get("category_name", "") for i in rows],
        )
    return X, names


def targets(preds: list[dict], gts: list[dict | None]) -> np.ndarray:
    """(N,) log(d* / d) clipped, NaN where unmatched."""
    return np.array(
        [
            np.clip(np.log(annotation_box(g).depth / prediction_box(p).depth), -CLIP, CLIP) if g is not None else np.nan
            for p, g in zip(preds, gts)
        ]
    )


def fit_ridge(X: np.ndarray, t: np.ndarray, lam: float) -> np.ndarray:
    """Ridge weights (F,) with features standardised and the bias (column 0) unpenalised."""
    mu, sd = X[:, 1:].mean(axis=0), X[:, 1:].std(axis=0) + 1e-9
    Z = np.concatenate([np.ones((len(X), 1)), (X[:, 1:] - mu) / sd], axis=1)
    P = lam * np.eye(Z.shape[1])
    P[0, 0] = 0.0
    w = np.linalg.solve(Z.T @ Z + P, Z.T @ t)
    return np.concatenate([[w[0] - np.sum(w[1:] * mu / sd)], w[1:] / sd])  # back to raw features


def moved_predictions(preds: list[dict], X: np.ndarray, names: list[str], model: RegressorModel) -> list[dict]:
    out = list(preds)
    for i, p in enumerate(preds):
        reg = model.datasets.get(names[i])
        if reg is None or reg.margin == NEVER or not np.all(np.isfinite(X[i])):
            continue
        t = float(reg.predict(X[i]))
        b = prediction_box(p)
        d = b.depth * float(np.exp(reg.shrink * t))
        if abs(t) > reg.margin and abs(d - b.depth) >= OK_BAND * b.s_obj:
            out[i] = with_box(p, b.with_depth(d))
    return out


def train_regressor(
    train_files: Sequence[Path],
    val_files: Sequence[Path],
    image_root,
    crossfit_dir,
    det_dir,
    fusion_path,
    groups: dict,
    ridges: Sequence[float],
    shrinks: Sequence[float],
    margins: Sequence[float],
    n_boot: int,
    seed: int,
) -> tuple[RegressorModel, dict]:
    from .closed_set import load_predictions

    t0 = time.perf_counter()
    fusion = FusionModel.load(fusion_path)
    train = TestSet.load(train_files, image_root)
    tp = load_predictions(train, Path(crossfit_dir))
    Xt, nt = feature_table(train, tp, fusion)
    tt = targets(tp, evaluated_only(tp, matched_gt(train, tp)))
    val = TestSet.load(val_files, image_root)
    vp = load_predictions(val, Path(det_dir))
    Xv, nv = feature_table(val, vp, fusion)
    tv = targets(vp, evaluated_only(vp, matched_gt(val, vp)))
    model = RegressorModel(fusion, {}, {})
    stats: dict = {}
    for name in sorted(set(nv)):
        tr = np.array([n == name for n in nt]) & np.isfinite(tt) & np.all(np.isfinite(Xt), axis=1)
        va = np.array([n == name for n in nv]) & np.isfinite(tv) & np.all(np.isfinite(Xv), axis=1)
        if tr.sum() < 50 or va.sum() < 10:
            stats[name] = {"skipped": f"{int(tr.sum())} train / {int(va.sum())} val matched objects"}
            continue
        mse = {
            lam: float(np.mean((np.clip(Xv[va] @ fit_ridge(Xt[tr], tt[tr], lam), -CLIP, CLIP) - tv[va]) ** 2))
            for lam in ridges
        }
        lam = min(mse, key=lambda k: (mse[k], -k))
        model.datasets[name] = DatasetRegressor(fit_ridge(Xt[tr], tt[tr], lam), ridge=lam, clip=CLIP)
        r2 = 1 - mse[lam] / float(np.var(tv[va]) + np.mean(tv[va]) ** 2)
        stats[name] = {
            "train_objects": int(tr.sum()),
            "val_objects": int(va.sum()),
            "ridge": lam,
            "val_mse_by_ridge": {str(k): round(v, 6) for k, v in mse.items()},
            "val_mse_no_move": round(float(np.mean(tv[va] ** 2)), 6),
            "val_r2_vs_no_move": round(r2, 4),
            "weights": dict(zip(FEATURES, np.round(model.datasets[name].weights, 5).tolist())),
        }
    base = ap3d(val, vp, groups)
    scores = {}
    for s in shrinks:
        for mg in margins:
            for reg in model.datasets.values():
                reg.shrink, reg.margin = s, mg
            scores[(s, mg)] = ap3d(val, moved_predictions(vp, Xv, nv, model), groups)["per_dataset"]
    chosen = {}
    for name, reg in model.datasets.items():
        key = max(scores, key=lambda k: ((scores[k][name]["AP3D"] or -1), k[1], -k[0]))
        reg.shrink, reg.margin = key
        chosen[name] = {
            "shrink": key[0],
            "margin": key[1],
            "val_AP3D": scores[key][name]["AP3D"],
            "val_AP3D_detector": base["per_dataset"][name]["AP3D"],
        }
    after = moved_predictions(vp, Xv, nv, model)
    never_move_unless_val_gain(val, vp, after, chosen, model.datasets, n_boot, seed)
    tried = len(ridges) * len(model.datasets) + len(scores)
    model.info = {
        "trained_on": "cross-fitted detector boxes of the train split",
        "crossfit_dir": str(crossfit_dir),
        "selected_on": [str(f) for f in val_files],
        "configurations_tried": tried,
        "note": "non-visual learned refiner (refineany3d.refine.regressor)",
    }
    final = moved_predictions(vp, Xv, nv, model)
    record = {
        "val_AP3D_detector": base["overall"],
        "val_AP3D_regressor": ap3d(val, final, groups)["overall"],
        "selection": {
            "chosen": chosen,
            "configurations_tried": tried,
            "grid": [
                {"shrink": k[0], "margin": k[1], **{n: v["AP3D"] for n, v in r.items()}} for k, r in scores.items()
            ],
        },
        "datasets": stats,
        "train_predictions": len(tp),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return model, record


__all__ = ["train_regressor"]

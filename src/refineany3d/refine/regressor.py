"""`regressor:models/scene_regressor.json`: a second stage trained on the detector's own boxes.

A NON-VISUAL learned refiner (issue 12, items 2, 3, 5): per sub-dataset, a ridge regression of
the log depth correction log(d* / d) on numeric features of the detector's box in its scene
(no GT field): the scene fusion's move and both ground opinions with their sds
(refine.scene / refine.fusion), the detector's Laplace scale b = -log(score), log(d / s_obj),
the geometric fit of the box to its own 2D box (log d_fit / d), a 2D-box-at-the-border flag,
and the plane fit's consistency (chi2, number of boxes). It is trained on CROSS-FITTED detector
boxes of the train split (stage crossfit: boxes from detectors that never saw those images),
and its ridge strength, shrink and margin (per-object abstention: move only when the predicted
|log d*/d| clears it) are chosen on val. The move is d' = d exp(shrink x prediction).

    {"kind": "scene-regressor", "fusion": <the scene-fusion calibration it reads>,
     "datasets": {name: {"weights": [...], "shrink": s, "margin": m (null = never)}}, "features": [...]}
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry.box import Box3D
from .backends.geometric import fit_depth
from .fusion import NEVER, OK_BAND, DatasetFusion, FusionModel, image_hints, read_model_json
from .scene import GroundHint

FEATURES = (
    "bias",
    "fused_move",
    "row_available",
    "row_log_diff",
    "row_sd",
    "center_available",
    "center_log_diff",
    "center_sd",
    "laplace_b",
    "log_depth_over_size",
    "geometric_fit_log_diff",
    "box2d_at_border",
    "log1p_chi2",
    "inv_boxes",
)


def features(
    box: Box3D,
    box2d: np.ndarray,
    score: float | None,
    K: np.ndarray,
    image_size: tuple[int, int],
    hint: GroundHint | None,
    cal: DatasetFusion,
    category: str = "",
) -> np.ndarray:
    """(F,) the numeric features of one detector box (order: FEATURES)."""
    d = box.depth
    unit = replace(cal, shrink=1.0)
    row = hint is not None and hint.row is not None and cal.use_row
    ctr = hint is not None and hint.center is not None and cal.use_center
    rb = cal.row_bias_by_category.get(category, cal.row_bias)
    cb = cal.center_bias_by_category.get(category, cal.center_bias)
    b = -np.log(min(max(score, 1e-9), 1 - 1e-9)) if score is not None else 0.5
    fit = fit_depth(box, K, box2d, image_size, steps=96)
    w, h = image_size
    border = float(box2d[0] <= 1.5 or box2d[1] <= 1.5 or box2d[2] >= w - 2.5 or box2d[3] >= h - 2.5)
    return np.array(
        [
            1.0,
            unit.fused_log_move(d, score, hint, category),
            float(row),
            np.log(hint.row / d) - rb if row else 0.0,
            hint.row_sd if row else 0.0,
            float(ctr),
            np.log(hint.center / d) - cb if ctr else 0.0,
            min(hint.center_sd, 1.0) if ctr else 0.0,
            b,
            np.log(d / box.s_obj),
            np.log(fit / d),
            border,
            np.log1p(hint.chi2_dof) if hint is not None else 0.0,
            1.0 / (1 + (hint.n_boxes if hint is not None else 0)),
        ]
    )


@dataclass
class DatasetRegressor:
    weights: np.ndarray  # (F,)
    shrink: float = 1.0
    margin: float = 0.0  # minimum |predicted log d*/d| for a move; inf = never
    ridge: float = 1.0
    clip: float = 0.3  # predictions are clipped to +-clip in log depth

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(x) @ self.weights, -self.clip, self.clip)


@dataclass
class RegressorModel:
    fusion: FusionModel
    datasets: dict[str, DatasetRegressor] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        ds = {
            k: {
                "weights": v.weights.tolist(),
                "shrink": v.shrink,
                "ridge": v.ridge,
                "clip": v.clip,
                "margin": None if v.margin == NEVER else v.margin,
            }
            for k, v in self.datasets.items()
        }
        return {
            "kind": "scene-regressor",
            "features": list(FEATURES),
            "fusion": self.fusion.to_json(),
            "datasets": ds,
            "info": self.info,
        }

    @classmethod
    def load(cls, path: str | Path) -> RegressorModel:
        path = Path(path)
        raw = read_model_json(path, "scene-regressor model", "train_regressor")
        if not isinstance(raw, dict) or raw.get("kind") != "scene-regressor" or raw.get("features") != list(FEATURES):
            raise DataError(path, None, f"not a scene-regressor model with features {list(FEATURES)}")
        out = {}
        for name, d in raw["datasets"].items():
            m = d.get("margin")
            out[name] = DatasetRegressor(
                np.asarray(d["weights"], dtype=np.float64),
                float(d["shrink"]),
                NEVER if m is None else float(m),
                float(d.get("ridge", 1.0)),
                float(d.get("clip", 0.3)),
            )
        return cls(FusionModel.from_json(raw["fusion"], path), out, raw.get("info", {}))


def image_features(
    cal: DatasetFusion,
    boxes: Sequence[Box3D],
    boxes2d: Sequence[np.ndarray],
    scores,
    K,
    image_size,
    categories: Sequence[str] | None = None,
):
    """(N, F) features of one image's boxes (the leave-one-out ground hints computed here)."""
    hints = image_hints(cal, boxes, boxes2d, K, image_size)
    categories = [""] * len(boxes) if categories is None else categories
    return np.array(
        [
            features(b, b2, s, K, image_size, h, cal, c)
            for b, b2, s, h, c in zip(boxes, boxes2d, scores, hints, categories)
        ]
    )


def regressor_targets(
    model: RegressorModel,
    dataset: str,
    boxes: Sequence[Box3D],
    boxes2d,
    scores,
    K,
    image_size,
    categories: Sequence[str] | None = None,
) -> list[float | None]:
    """The depth each box of ONE image moves to (None = no move)."""
    cal, reg = model.fusion.for_dataset(dataset), model.datasets.get(dataset)
    if cal is None or reg is None or reg.margin == NEVER or not boxes:
        return [None] * len(boxes)
    pred = reg.predict(image_features(cal, boxes, boxes2d, scores, K, image_size, categories))  # (N,)
    out: list[float | None] = []
    for box, t in zip(boxes, pred):
        d = box.depth * float(np.exp(reg.shrink * t))
        out.append(d if abs(t) > reg.margin and abs(d - box.depth) >= OK_BAND * box.s_obj else None)
    return out


__all__ = ["FEATURES", "DatasetRegressor", "RegressorModel", "features", "image_features", "regressor_targets"]

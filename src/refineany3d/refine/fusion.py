"""Uncertainty-weighted fusion of the detector's depth with the ground plane's (issue 12, item 6).

A NON-VISUAL refiner: it never looks at the crop. Per image it fits the ground plane from the
detector's own boxes (refine.scene, leave-one-out) and moves each box along its ray to

    log d_f = sum_j w_j log z_j / sum_j w_j,   w_j = 1 / s_j^2,   d' = d exp(shrink (log d_f - log d))

over three opinions: the detector's depth d (s_d = c x sqrt(2) x b, b = -log(score) its Laplace
scale, c fitted on val), and the two ground depths of refine.scene, `row` (2D bottom row on the
plane) and `center` (bottom face on the plane), each bias-corrected (median log ratio on val)
with s^2 = (the fit's propagated sd)^2 + floor^2 (the floor fitted on val). A move is made only
when |log d_f - log d| > margin (per sub-dataset, chosen on val AP3D; "never" when no margin
keeps the val gain's bootstrap lower bound >= 0) and is at least the ok band (0.10 s_obj), so
the emitted token always describes the move. It changes the step contract: the move is w x
the disagreement, not a fixed step; the second call answers <depth_ok>.

The calibration lives in one JSON (stage calibrate_fusion, `models/fusion.json`):
    {"kind": "scene-fusion", "datasets": {name: {prior, det_scale, bias, ground_scale, ground_floor,
     margin, rel_sd}}, "default": name | null, ...}
Inference reads only the detector's boxes, 2D boxes, scores, K and the image size, never a GT field.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry.box import Box3D
from .scene import GroundHint, GroundPrior, ground_hints

NEVER = float("inf")
OK_BAND = 0.10  # |move| / s_obj below this is <depth_ok> (actions.target_action)


@dataclass
class DatasetFusion:
    """The fusion's calibration for one sub-dataset (fitted on val; the ground prior on train GT)."""

    prior: GroundPrior
    det_scale: float = 1.0  # s_d = hypot(det_scale * sqrt(2) * b, det_floor), b = -log(score)
    det_floor: float = 0.01
    row_bias: float = 0.0  # median log(z_row / d*) on val
    row_floor: float = 0.03  # s_row = hypot(fit sd, row_floor)
    center_bias: float = 0.0
    center_floor: float = 0.05
    use_row: bool = True
    use_center: bool = True
    row_bias_by_category: dict[str, float] = field(default_factory=dict)  # shrunk to row_bias by count
    center_bias_by_category: dict[str, float] = field(default_factory=dict)
    shrink: float = 1.0  # the move actually made = shrink x the fused move
    margin: float = 0.0  # minimum |log d_f - log d| for a move; inf = never move
    rel_sd: float = 0.07  # the detector's relative depth sd used to weight the plane fit

    def det_sd(self, score: float | None) -> float:
        if score is None or not np.isfinite(score) or score <= 0:
            return max(self.det_floor, self.rel_sd)
        b = -np.log(min(score, 1.0 - 1e-9))
        return float(np.hypot(self.det_scale * np.sqrt(2.0) * b, self.det_floor))

    def ground_log_depths(self, hint: GroundHint | None, category: str = "") -> dict[str, float]:
        """The bias-corrected log depth of each ground opinion this calibration uses (`row`, then
        `center`; per category where calibrated)."""
        out = {}
        if hint is not None and self.use_row and hint.row is not None:
            out["row"] = np.log(hint.row) - self.row_bias_by_category.get(category, self.row_bias)
        if hint is not None and self.use_center and hint.center is not None:
            out["center"] = np.log(hint.center) - self.center_bias_by_category.get(category, self.center_bias)
        return out

    def opinions(self, hint: GroundHint | None, category: str = "") -> list[tuple[float, float]]:
        """(log depth, sd) of each ground opinion, bias-corrected (per category where calibrated);
        sd = hypot(the fit's propagated sd, the opinion's floor)."""
        return [
            (m, float(np.hypot(getattr(hint, f"{k}_sd"), getattr(self, f"{k}_floor"))))
            for k, m in self.ground_log_depths(hint, category).items()
        ]

    def fused_log_move(self, depth: float, score: float | None, hint: GroundHint | None, category: str = "") -> float:
        """shrink x log(d_f / d), d_f the inverse-variance mean of the detector and the ground (0 without one)."""
        ops = self.opinions(hint, category)
        if not ops:
            return 0.0
        sd = self.det_sd(score)
        w = np.array([1.0 / sd**2] + [1.0 / s**2 for _, s in ops])
        x = np.array([np.log(depth)] + [m for m, _ in ops])
        return float(self.shrink * (w @ x / w.sum() - np.log(depth)))


@dataclass
class FusionModel:
    """Per-sub-dataset calibrations; `default` names the one used for an unknown dataset (or None = no move)."""

    datasets: dict[str, DatasetFusion] = field(default_factory=dict)
    default: str | None = None
    info: dict = field(default_factory=dict)

    def for_dataset(self, name: str) -> DatasetFusion | None:
        return self.datasets.get(name, self.datasets.get(self.default) if self.default else None)

    def to_json(self) -> dict:
        ds = {k: {**asdict(v), "margin": None if v.margin == NEVER else v.margin} for k, v in self.datasets.items()}
        return {"kind": "scene-fusion", "datasets": ds, "default": self.default, "info": self.info}

    @classmethod
    def from_json(cls, raw: dict, path: str | Path = "<fusion>") -> FusionModel:
        if not isinstance(raw, dict) or raw.get("kind") != "scene-fusion" or not isinstance(raw.get("datasets"), dict):
            raise DataError(path, None, "not a scene-fusion calibration (needs kind: scene-fusion and datasets)")
        out = {}
        for name, d in raw["datasets"].items():
            try:
                d = dict(d)
                prior = GroundPrior(**d.pop("prior"))
                margin = d.pop("margin", 0.0)
                out[name] = DatasetFusion(prior, margin=NEVER if margin is None else float(margin), **d)
            except (TypeError, ValueError, KeyError) as e:
                raise DataError(path, f"datasets.{name}", f"invalid calibration: {e}") from None
        return cls(out, raw.get("default"), raw.get("info", {}))

    @classmethod
    def load(cls, path: str | Path) -> FusionModel:
        path = Path(path)
        return cls.from_json(read_model_json(path, "scene-fusion calibration", "calibrate_fusion"), path)


def read_model_json(path: Path, what: str, stage: str):
    """The parsed JSON of a scene backend's model file, or a DataError naming the file (missing:
    which stage writes it; unreadable: why)."""
    if not path.is_file():
        raise DataError(path, None, f"no {what} here (run the {stage} stage)")
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(path, None, f"not JSON: {e}") from None


def image_hints(
    cal: DatasetFusion,
    boxes: Sequence[Box3D],
    boxes2d: Sequence[np.ndarray],
    K: np.ndarray,
    image_size: tuple[int, int],
) -> list[GroundHint | None]:
    """The leave-one-out ground hints of one image's boxes under a dataset's calibration."""
    return ground_hints(boxes, boxes2d, K, image_size, cal.prior, cal.rel_sd)


def object_hints(cal: DatasetFusion | None, objects: Sequence) -> list[tuple[object, GroundHint | None]]:
    """(object, leave-one-out ground hint) of the objects of ONE image that join the plane fit (a 2D
    box, the image size and a score; RefineObject / Query fields); [] without a calibration."""
    usable = [o for o in objects if o.box2d is not None and o.image_size is not None and o.score is not None]
    if cal is None or not usable:
        return []
    boxes, boxes2d = [o.box for o in usable], [np.asarray(o.box2d) for o in usable]
    return list(zip(usable, image_hints(cal, boxes, boxes2d, np.asarray(usable[0].K), usable[0].image_size)))


def target_depths(
    cal: DatasetFusion | None,
    boxes: Sequence[Box3D],
    boxes2d: Sequence[np.ndarray],
    scores: Sequence[float | None],
    K: np.ndarray,
    image_size: tuple[int, int],
    hints: list[GroundHint | None] | None = None,
    categories: Sequence[str] | None = None,
) -> list[float | None]:
    """The depth each box of ONE image moves to (None = no move: no hint, under the margin, or
    inside the ok band)."""
    if cal is None or cal.margin == NEVER or not boxes:
        return [None] * len(boxes)
    hints = image_hints(cal, boxes, boxes2d, K, image_size) if hints is None else hints
    categories = [""] * len(boxes) if categories is None else categories
    out: list[float | None] = []
    for box, score, hint, cat in zip(boxes, scores, hints, categories):
        move = cal.fused_log_move(box.depth, score, hint, cat)
        d = box.depth * float(np.exp(move))
        keep = abs(move) > cal.margin and abs(d - box.depth) >= OK_BAND * box.s_obj
        out.append(d if keep else None)
    return out


__all__ = ["DatasetFusion", "FusionModel", "NEVER", "image_hints", "object_hints", "target_depths"]

"""`gainhead:MODEL.json`: a head that predicts the IoU gain of every action (issue 12, items 2-3).

A NON-VISUAL learned refiner that keeps the paper's step contract: at each call it answers one
of the 7 action tokens and the loop moves the box by that token's fixed step (dir x alpha x
s_obj; T_max = 2). Per sub-dataset a small MLP maps the numeric features of the current box in
its scene (refine.regressor.FEATURES: the scene fusion's move, both ground opinions with their
sds, the detector's Laplace scale, log(d / s_obj), the geometric fit to its own 2D box, ...) to
the change of 3D IoU with the GT box that each of the 6 moving actions would make
(`action_gains`; `<depth_ok>` gains 0 by definition). The decision is the best action, and
`<depth_ok>` unless its predicted gain clears the dataset's margin (chosen on val; "never" when
the val gain's bootstrap lower bound is below 0), so abstention is per object.

It is trained (stage train_gain_head; refineany3d.experiments.gain_head) on the CROSS-FITTED
detector boxes of the train split and on copies of them moved by each action (the states a
second call meets). Inference reads the detector's boxes, 2D boxes, scores, K and the image
size, never a GT field; it changes depth only (the loop's contract).

    {"kind": "gain-head", "features": [...], "actions": [...], "fusion": <scene-fusion calibration>,
     "datasets": {name: {"mu": [...], "sd": [...], "layers": [[W, b], ...], "margin": m | null}}}
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import ALL_ACTIONS, Action
from ..errors import DataError
from ..geometry.box import Box3D
from .base import Decision, Query
from .fusion import NEVER, FusionModel, object_hints, read_model_json
from .loop import MIN_DEPTH
from .regressor import FEATURES, features

Z_CLIP = 6.0  # standardised inputs are clipped to +-Z_CLIP sd: a box unlike any training box is not extrapolated
MOVES = ALL_ACTIONS[:6]  # the moving actions, in Action.index order; <depth_ok> is index 6
OK = ALL_ACTIONS[6]


def moved(box: Box3D, action: Action) -> Box3D:
    """The box after one loop step with this action (refine.loop.next_depth's rule)."""
    return box.with_depth(max(box.depth + action.depth_delta(box.s_obj), MIN_DEPTH))


def action_gains(boxes: Sequence[Box3D], gts: Sequence[Box3D]) -> np.ndarray:
    """(N, 7) 3D IoU with the GT after each action minus the IoU now (column 6, ok, is 0)."""
    from ..geometry.iou import box3d_iou_paired

    if not boxes:
        return np.zeros((0, 7))
    gt = np.stack([g.corners() for g in gts])  # (N, 8, 3)
    now = box3d_iou_paired(np.stack([b.corners() for b in boxes]), gt)  # (N,)
    out = np.zeros((len(boxes), 7))
    for a in MOVES:
        out[:, a.index] = box3d_iou_paired(np.stack([moved(b, a).corners() for b in boxes]), gt) - now
    return out


def best_actions(gains: np.ndarray, eps: float = 1e-9) -> list[Action]:
    """The action of largest gain per row of (N, 7) gains; `<depth_ok>` unless a move gains > eps."""
    out = []
    for g in np.asarray(gains):
        k = int(np.argmax(g[:6]))
        out.append(MOVES[k] if g[k] > eps else OK)
    return out


@dataclass
class MLP:
    """Standardised, clipped input -> ReLU hidden layers -> (6,) predicted IoU gains, clipped to [-1, 1]."""

    mu: np.ndarray  # (F,)
    sd: np.ndarray  # (F,)
    layers: list[tuple[np.ndarray, np.ndarray]]  # [(W (in, out), b (out,)), ...]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = np.clip((np.atleast_2d(x) - self.mu) / self.sd, -Z_CLIP, Z_CLIP)  # (N, F)
        for k, (W, b) in enumerate(self.layers):
            h = h @ W + b
            if k < len(self.layers) - 1:
                h = np.maximum(h, 0.0)
        return np.clip(h, -1.0, 1.0)  # (N, 6)

    def to_json(self) -> dict:
        return {
            "mu": self.mu.tolist(),
            "sd": self.sd.tolist(),
            "layers": [[W.tolist(), b.tolist()] for W, b in self.layers],
        }

    @classmethod
    def from_json(cls, raw: dict) -> MLP:
        layers = [(np.asarray(W, dtype=np.float64), np.asarray(b, dtype=np.float64)) for W, b in raw["layers"]]
        return cls(np.asarray(raw["mu"], dtype=np.float64), np.asarray(raw["sd"], dtype=np.float64), layers)


@dataclass
class DatasetGainHead:
    mlp: MLP
    margin: float = 0.0  # minimum predicted gain (IoU) of the best move; inf = never move

    def decide(self, x: np.ndarray) -> list[Action]:
        """The action per row of (N, F) features."""
        g = self.mlp(x)  # (N, 6)
        k = np.argmax(g, axis=1)
        return [MOVES[int(j)] if g[i, j] > self.margin else OK for i, j in enumerate(k)]


@dataclass
class GainHeadModel:
    fusion: FusionModel
    datasets: dict[str, DatasetGainHead] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        ds = {
            k: {**v.mlp.to_json(), "margin": None if v.margin == NEVER else v.margin} for k, v in self.datasets.items()
        }
        return {
            "kind": "gain-head",
            "features": list(FEATURES),
            "actions": [a.tokens for a in MOVES],
            "fusion": self.fusion.to_json(),
            "datasets": ds,
            "info": self.info,
        }

    @classmethod
    def load(cls, path: str | Path) -> GainHeadModel:
        path = Path(path)
        raw = read_model_json(path, "gain-head model", "train_gain_head")
        if not isinstance(raw, dict) or raw.get("kind") != "gain-head" or raw.get("features") != list(FEATURES):
            raise DataError(path, None, f"not a gain-head model with features {list(FEATURES)}")
        out = {}
        for name, d in raw["datasets"].items():
            try:
                m = d.get("margin")
                out[name] = DatasetGainHead(MLP.from_json(d), NEVER if m is None else float(m))
            except (TypeError, ValueError, KeyError) as e:
                raise DataError(path, f"datasets.{name}", f"invalid gain head: {e}") from None
        return cls(FusionModel.from_json(raw["fusion"], path), out, raw.get("info", {}))


@dataclass(frozen=True)
class SceneContext:
    """What prepare_image leaves on an object for its later calls: its leave-one-out ground hint."""

    hint: object | None  # refine.scene.GroundHint, or None when the plane gave this box no opinion


class GainHeadDecider:
    """Per call: the features of the current box (ground hint fixed per image) -> best action or ok."""

    name = "gain-head"
    needs_image = False  # non-visual: the loop renders nothing for it

    def __init__(self, model: str | Path | GainHeadModel):
        self.model = model if isinstance(model, GainHeadModel) else GainHeadModel.load(model)

    def prepare_image(self, objects: Sequence) -> None:
        """Fit the image's ground plane (leave-one-out) once; each object keeps its hint in .scene."""
        for o in objects:
            o.scene = None
        for o, h in object_hints(self.model.fusion.for_dataset(objects[0].dataset), objects):
            o.scene = SceneContext(h)

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        return [Decision(a) for a in self.actions(queries)]

    def actions(self, queries: Sequence[Query]) -> list[Action]:
        out = [OK] * len(queries)
        by_ds: dict[str, list[int]] = {}
        for i, q in enumerate(queries):
            head = self.model.datasets.get(q.dataset)
            if q.scene is not None and head is not None and head.margin != NEVER:
                by_ds.setdefault(q.dataset, []).append(i)
        for name, rows in by_ds.items():
            cal = self.model.fusion.for_dataset(name)
            X = np.stack([query_features(queries[i], cal) for i in rows])  # (n, F)
            for i, a in zip(rows, self.model.datasets[name].decide(X)):
                out[i] = a
        return out


def query_features(q: Query, cal) -> np.ndarray:
    """(F,) features of one query's current box with the hint its image's prepare_image fitted
    (none when no prepare_image ran, e.g. a crop judged alone)."""
    hint = getattr(q.scene, "hint", None)
    return features(q.box, np.asarray(q.box2d), q.score, np.asarray(q.K), q.image_size, hint, cal, q.category)


def make_gain_head(spec: str, threads: int = 2, **_) -> GainHeadDecider:
    return GainHeadDecider(spec.split(":", 1)[1])


__all__ = [
    "MLP",
    "MOVES",
    "DatasetGainHead",
    "GainHeadDecider",
    "GainHeadModel",
    "action_gains",
    "best_actions",
    "SceneContext",
    "make_gain_head",
    "moved",
    "query_features",
]

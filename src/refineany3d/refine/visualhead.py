"""`vgainhead:MODEL.json`: the IoU-gain head that also looks at the crop (issue 12, items 2, 3, 5).

The gain head (refine.gainhead) reads the scene and never the image, so it moves detector boxes
well but cannot judge a perturbed box on its own (Refine3D Standard DirAcc 48). The decision CNN
judges the crop well (Refine3D 89) but misreads the detector's boxes (closed set -10 AP3D). This
backend gives one MLP per sub-dataset both: refine.regressor.FEATURES of the current box in its
scene AND the CNN's action probabilities on the rendered crop (p(closer, ok, farther), p(small,
medium, large); VISUAL_FEATURES) and whether the box has a detector score, and predicts the
change of 3D IoU with GT of each moving action as the gain head does. It is trained (stage
train_visual_head; experiments.visual_head) on the cross-fitted detector boxes of the train split
with their moved copies AND on the paper's slot samples of the train split (perturbed GT boxes, no
detector, no scene), so the same head learns when the crop can be trusted.

Abstention has two margins per sub-dataset, both chosen on val: `margin` for a box that comes with
a detector score (the closed-set regime, val AP3D; "never" where the bootstrap lower bound of the
val gain is below 0) and `margin_no_score` for a box without one (the perturbed-GT regime, val
Refine3D DirAcc): a box with no detector confidence cannot be held to the detector's calibration.
Inference reads the detector's boxes, 2D boxes, scores, K, the image size and the crop; never a GT
field; it changes depth only (the loop's contract).

With `plans` (params visual_head.plans; a second model, `plans_seed<s>.json`, beside the steps-only
one) the head also scores the gain head's scene plans (refine.gainhead.PLANS: the fused depth and
the two ground opinions) with the same range rule (no plan for a box beyond Z_CLIP sd of the
training mean): backend `gain-head-visual-plans`. A box with no scene (a crop judged alone, as in
Refine3D) has no plan and keeps the fixed steps, so the crop still decides there.

    {"kind": "visual-gain-head", "features": [...FEATURES, "has_score", ...VISUAL_FEATURES],
     "cnn": "models/decision_cam.onnx", "fusion": <scene-fusion calibration>,
     "datasets": {name: {"mu", "sd", "layers", "margin": m | null, "margin_no_score": m | null}},
     "plans": [...] (only when it scores plans; its outputs are then 6 moves + the plans)}
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import Action
from ..errors import DataError
from .base import Decision, Query
from .fusion import NEVER, FusionModel, read_model_json
from .gainhead import (
    MLP,
    MOVES,
    OK,
    PLANS,
    Z_CLIP,
    GainHeadDecider,
    choose_plans,
    no_plans,
    plan_depths,
    query_features,
)
from .regressor import FEATURES

VISUAL_FEATURES = ("p_closer", "p_ok", "p_farther", "p_small", "p_medium", "p_large")
# has_score: 1 when the box comes with a detector score. The scene features alone cannot say so
# (a missing score reads as laplace_b 0.5, which a real score of 0.61 also gives), and the crop is
# to be trusted differently for the detector's boxes than for perturbed GT.
ALL_FEATURES = (*FEATURES, "has_score", *VISUAL_FEATURES)


def cnn_probs(cnn, queries: Sequence[Query]) -> np.ndarray:
    """(N, 6) the CNN's direction and magnitude probabilities on the queries' rendered crops."""
    from ..decision.codec import softmax

    out = []
    for i in range(0, len(queries), cnn.batch_size):
        d, m = cnn.logits(*cnn.inputs(queries[i : i + cnn.batch_size]))  # (B, 3), (B, 3)
        out.append(np.concatenate([softmax(d), softmax(m)], axis=1))
    return np.concatenate(out, axis=0) if out else np.zeros((0, 6))


def scene_features(q: Query, cal) -> np.ndarray:
    """(F + 1,) FEATURES of one query's box (with its image's ground hint when prepare_image fitted
    one) and has_score."""
    return np.append(query_features(q, cal), float(q.score is not None))


@dataclass
class VisualDatasetHead:
    mlp: MLP
    margin: float = 0.0  # boxes with a detector score (closed-set regime); NEVER = never move
    margin_no_score: float = 0.0  # boxes without one (perturbed-GT regime)
    plan_range: float = Z_CLIP  # plans offered only within this many training sd (refine.gainhead.choose_plans)

    def margin_of(self, score: float | None) -> float:
        return self.margin if score is not None else self.margin_no_score

    def decide(self, x: np.ndarray, scores: Sequence[float | None]) -> list[Action]:
        """The action per row of (N, F + 7) features: the best move if its predicted gain clears the margin."""
        none = no_plans(self.mlp, len(np.atleast_2d(x)))  # (N, P) nan: a plan head offers its moves only
        return [d.action for d in self.decide_plans(x, scores, [], none)]

    def decide_plans(
        self, x: np.ndarray, scores: Sequence[float | None], boxes: Sequence, plans: np.ndarray
    ) -> list[Decision]:
        """The decision per row of (N, F + 7) features: the best of the 6 moves and the (N, P) plan
        depths (nan = none) if its predicted gain clears the row's margin (by detector score or none)."""
        margins = np.array([self.margin_of(s) for s in scores], dtype=np.float64)  # (N,)
        return choose_plans(self.mlp, x, boxes, plans, margins, self.plan_range)


def margin_json(m: float) -> float | None:
    return None if m == NEVER else m


def margin_value(m) -> float:
    return NEVER if m is None else float(m)


@dataclass
class VisualGainHeadModel:
    fusion: FusionModel
    cnn: str  # path of the decision model whose probabilities are inputs
    datasets: dict[str, VisualDatasetHead] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    plans: tuple[str, ...] = ()  # scene plans scored beside the 6 moves (refine.gainhead.PLANS); () = steps only

    def to_json(self) -> dict:
        ds = {
            k: {**v.mlp.to_json(), "margin": margin_json(v.margin), "margin_no_score": margin_json(v.margin_no_score)}
            for k, v in self.datasets.items()
        }
        return {
            "kind": "visual-gain-head",
            "features": list(ALL_FEATURES),
            "actions": [a.tokens for a in MOVES],
            "cnn": self.cnn,
            "fusion": self.fusion.to_json(),
            "datasets": ds,
            "info": self.info,
            **({"plans": list(self.plans)} if self.plans else {}),
        }

    @classmethod
    def load(cls, path: str | Path) -> VisualGainHeadModel:
        path = Path(path)
        raw = read_model_json(path, "visual gain-head model", "train_visual_head")
        if (
            not isinstance(raw, dict)
            or raw.get("kind") != "visual-gain-head"
            or raw.get("features") != list(ALL_FEATURES)
        ):
            raise DataError(path, None, f"not a visual gain-head model with features {list(ALL_FEATURES)}")
        plans = tuple(raw.get("plans", []))
        if any(p not in PLANS for p in plans):
            raise DataError(path, "plans", f"unknown scene plans {list(plans)}; known: {list(PLANS)}")
        if not isinstance(raw.get("cnn"), str):
            raise DataError(path, "cnn", "the decision model whose probabilities the head reads is missing")
        heads = {name: dataset_head(path, name, d, len(plans)) for name, d in raw["datasets"].items()}
        return cls(FusionModel.from_json(raw["fusion"], path), raw["cnn"], heads, raw.get("info", {}), plans)


def dataset_head(path: Path, name: str, d: dict, n_plans: int) -> VisualDatasetHead:
    """One sub-dataset's head of a model file, its outputs checked against the model's plans."""
    try:
        head = VisualDatasetHead(
            MLP.from_json(d), margin_value(d.get("margin")), margin_value(d.get("margin_no_score"))
        )
    except (TypeError, ValueError, KeyError) as e:
        raise DataError(path, f"datasets.{name}", f"invalid gain head: {e}") from None
    if head.mlp.layers[-1][1].shape != (6 + n_plans,):
        raise DataError(path, f"datasets.{name}", f"the head's outputs are not 6 moves + {n_plans} plans")
    return head


class VisualGainHeadDecider(GainHeadDecider):
    """Per call: scene features of the current box + the CNN's probabilities on its crop -> best
    action or ok. The per-image ground fit (prepare_image) and decide() are the gain head's."""

    name = "gain-head-visual"
    plans_name = "gain-head-visual-plans"  # a head that scores scene plans: its own row everywhere
    needs_image = True

    def __init__(self, model: str | Path | VisualGainHeadModel, threads: int = 2, cnn=None):
        from .backends import make_decider

        self.model = model if isinstance(model, VisualGainHeadModel) else VisualGainHeadModel.load(model)
        if self.model.plans:
            self.name = self.plans_name
        self.cnn = cnn if cnn is not None else make_decider(self.model.cnn, threads=threads)
        if not hasattr(self.cnn, "logits"):
            raise ValueError(f"{self.model.cnn}: the visual gain head needs a CNN decision model (one with logits)")
        self.crop = getattr(self.cnn, "crop", None)  # the crops the CNN was trained on

    def actions(self, queries: Sequence[Query]) -> list[Action]:
        return [d.action for d in self.decisions(queries)]

    def decisions(self, queries: Sequence[Query]) -> list[Decision]:
        out = [Decision(OK)] * len(queries)
        by_ds: dict[str, list[int]] = {}
        for i, q in enumerate(queries):
            head = self.model.datasets.get(q.dataset)
            if head is not None and self.model.fusion.for_dataset(q.dataset) is not None:
                if head.margin_of(q.score) != NEVER:
                    by_ds.setdefault(q.dataset, []).append(i)
        for name, rows in by_ds.items():
            qs = [queries[i] for i in rows]
            X = self.inputs(qs, name)  # (n, F + 7)
            P = self.plan_table(qs, name)  # (n, plans)
            head = self.model.datasets[name]
            for i, d in zip(rows, head.decide_plans(X, [q.score for q in qs], [q.box for q in qs], P)):
                out[i] = d
        return out

    def plan_table(self, queries: Sequence[Query], dataset: str) -> np.ndarray:
        """(N, P) each scene plan's depth (nan: none; every plan of a query without a scene hint)."""
        cal = self.model.fusion.for_dataset(dataset)
        hints = [getattr(q.scene, "hint", None) for q in queries]
        boxes, scores, cats = [q.box for q in queries], [q.score for q in queries], [q.category for q in queries]
        return plan_depths(self.model.plans, boxes, scores, hints, cal, cats)

    def inputs(self, queries: Sequence[Query], dataset: str) -> np.ndarray:
        """(N, F + 7) the head's inputs for queries of one sub-dataset."""
        cal = self.model.fusion.for_dataset(dataset)
        S = np.stack([scene_features(q, cal) for q in queries])  # (N, F + 1)
        return np.concatenate([S, cnn_probs(self.cnn, queries)], axis=1)


def make_visual_gain_head(spec: str, threads: int = 2, **_) -> VisualGainHeadDecider:
    return VisualGainHeadDecider(spec.split(":", 1)[1], threads)


__all__ = [
    "ALL_FEATURES",
    "VISUAL_FEATURES",
    "VisualDatasetHead",
    "VisualGainHeadDecider",
    "VisualGainHeadModel",
    "cnn_probs",
    "dataset_head",
    "make_visual_gain_head",
    "scene_features",
]

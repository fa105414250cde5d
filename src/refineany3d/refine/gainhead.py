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

With `plans` (params gain_head.plans; a second model, `plans_seed<s>.json`, beside the steps-only
one) the head also scores scene plans: the depth the scene fusion would move the box to (`fused`)
and the two bias-corrected ground opinions (`row`, `center`). A chosen plan moves the box to its
depth with the token of that move (like geometric fitting and the fusion backend), so this variant
changes the step contract; a plan inside the ok band (< 0.10 s_obj away) is not offered, nor to a
box with an input beyond Z_CLIP sd of the training mean (a plan's move has no bound, and there the
head extrapolates; such a box keeps the fixed steps). Its
backend name is `gain-head-plans`, so its rows never share a name with the steps-only head's.

It is trained (stage train_gain_head; refineany3d.experiments.gain_head) on the CROSS-FITTED
detector boxes of the train split and on copies of them moved by each action (the states a
second call meets). Inference reads the detector's boxes, 2D boxes, scores, K and the image
size, never a GT field; it changes depth only (the loop's contract).

    {"kind": "gain-head", "features": [...], "actions": [...], "fusion": <scene-fusion calibration>,
     "datasets": {name: {"mu": [...], "sd": [...], "layers": [[W, b], ...], "margin": m | null}},
     "plans": [...] (only when it scores plans; its outputs are then 6 moves + the plans)}
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import ALL_ACTIONS, Action, target_action
from ..errors import DataError
from ..geometry.box import Box3D
from .base import Decision, Query
from .fusion import NEVER, OK_BAND, DatasetFusion, FusionModel, object_hints, read_model_json
from .loop import MIN_DEPTH
from .regressor import FEATURES, features

Z_CLIP = 6.0  # standardised inputs are clipped to +-Z_CLIP sd: a box unlike any training box is not extrapolated
MOVES = ALL_ACTIONS[:6]  # the moving actions, in Action.index order; <depth_ok> is index 6
OK = ALL_ACTIONS[6]
PLANS = ("fused", "row", "center")  # scene plans a head may also score (GainHeadModel.plans)


def plan_depth(name: str, box: Box3D, score: float | None, hint, cal: DatasetFusion, category: str = "") -> float:
    """The depth a scene plan moves the box to, or nan when it has none or stays inside the ok band
    (so the token emitted with it always describes the move):
    `fused` the scene fusion's calibrated move, `row` / `center` the bias-corrected ground opinion."""
    if name not in PLANS:
        raise ValueError(f"unknown scene plan {name!r}; known: {list(PLANS)}")
    if hint is None:
        return float("nan")
    d = box.depth
    if name == "fused":
        target = d * float(np.exp(cal.fused_log_move(d, score, hint, category)))
    else:
        target = float(np.exp(cal.ground_log_depths(hint, category).get(name, np.nan)))
    ok = np.isfinite(target) and target >= MIN_DEPTH and abs(target - d) >= OK_BAND * box.s_obj
    return float(target) if ok else float("nan")


def moved(box: Box3D, action: Action) -> Box3D:
    """The box after one loop step with this action (refine.loop.next_depth's rule)."""
    return box.with_depth(max(box.depth + action.depth_delta(box.s_obj), MIN_DEPTH))


def plan_depths(plans: Sequence[str], boxes, scores, hints, cal: DatasetFusion, categories) -> np.ndarray:
    """(N, P) each plan's depth for N boxes of one dataset (nan = none)."""
    rows = [[plan_depth(p, b, s, h, cal, c) for p in plans] for b, s, h, c in zip(boxes, scores, hints, categories)]
    return np.array(rows, dtype=np.float64).reshape(len(boxes), len(plans))


def action_gains(boxes: Sequence[Box3D], gts: Sequence[Box3D], plans: np.ndarray | None = None) -> np.ndarray:
    """(N, 7 + P) 3D IoU with the GT after each action minus the IoU now (column 6, ok, is 0);
    columns 7.. the same for each scene plan's depth in (N, P) `plans` (nan where it has none)."""
    from ..geometry.iou import box3d_iou_paired

    n_plans = 0 if plans is None else plans.shape[1]
    if not boxes:
        return np.zeros((0, 7 + n_plans))
    gt = np.stack([g.corners() for g in gts])  # (N, 8, 3)
    now = box3d_iou_paired(np.stack([b.corners() for b in boxes]), gt)  # (N,)
    out = np.zeros((len(boxes), 7 + n_plans))
    for a in MOVES:
        out[:, a.index] = box3d_iou_paired(np.stack([moved(b, a).corners() for b in boxes]), gt) - now
    for k in range(n_plans):
        to = [b.with_depth(d) if np.isfinite(d) else b for b, d in zip(boxes, plans[:, k])]
        iou = box3d_iou_paired(np.stack([b.corners() for b in to]), gt)
        out[:, 7 + k] = np.where(np.isfinite(plans[:, k]), iou - now, np.nan)
    return out


def best_actions(gains: np.ndarray, eps: float = 1e-9) -> list[Action]:
    """The action of largest gain per row of (N, 7) gains; `<depth_ok>` unless a move gains > eps."""
    return [MOVES[k] if k >= 0 else OK for k in best_candidates(np.asarray(gains)[:, :6], eps)]


def candidate_gains(gains: np.ndarray) -> np.ndarray:
    """(N, 6 + P) the gains of the moves and plans of (N, 7 + P) action_gains (the ok column dropped)."""
    return np.concatenate([gains[:, :6], gains[:, 7:]], axis=1)


def best_candidates(gains: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """(N,) index into the (N, 6 + P) candidates of the largest gain, -1 (ok) unless one gains > eps;
    a nan (no plan) never wins."""
    g = np.where(np.isfinite(gains), gains, -np.inf)
    k = np.argmax(g, axis=1)
    return np.where(g[np.arange(len(g)), k] > eps, k, -1)


def no_plans(mlp: MLP, n: int) -> np.ndarray:
    """(n, P) all-nan plan depths for a head with P plan outputs: only the 6 moves are offered."""
    return np.full((n, mlp.layers[-1][1].shape[0] - 6), np.nan)


def within(z: np.ndarray, z_max: float) -> np.ndarray:
    """(N,) whether every standardised input of (N, F) z lies within +-z_max."""
    return (np.abs(z) <= z_max).all(axis=1)


@dataclass
class MLP:
    """Standardised, clipped input -> ReLU hidden layers -> (6,) predicted IoU gains, clipped to [-1, 1]."""

    mu: np.ndarray  # (F,)
    sd: np.ndarray  # (F,)
    layers: list[tuple[np.ndarray, np.ndarray]]  # [(W (in, out), b (out,)), ...]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.forward(self.standardise(x))

    def standardise(self, x: np.ndarray) -> np.ndarray:
        """(N, F) inputs in training sd from the training mean (not clipped)."""
        return (np.atleast_2d(x) - self.mu) / self.sd

    def forward(self, z: np.ndarray) -> np.ndarray:
        """(N, F) standardised inputs -> (N, 6 + P) gains; inputs beyond Z_CLIP sd are clipped."""
        h = np.clip(z, -Z_CLIP, Z_CLIP)  # (N, F)
        for k, (W, b) in enumerate(self.layers):
            h = h @ W + b
            if k < len(self.layers) - 1:
                h = np.maximum(h, 0.0)
        return np.clip(h, -1.0, 1.0)  # (N, 6)

    def inside(self, x: np.ndarray, z_max: float = Z_CLIP) -> np.ndarray:
        """(N,) whether every input lies within z_max training sd of the training mean, i.e. (at
        Z_CLIP) the head is not extrapolating (beyond that its inputs are clipped)."""
        return within(self.standardise(x), z_max)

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
    plan_range: float = (
        Z_CLIP  # plans offered only within this many training sd (inf: always; benchmarks/plan_guard.py)
    )

    def decide(self, x: np.ndarray) -> list[Action]:
        """The action per row of (N, F) features (a head without plans)."""
        return [d.action for d in self.decide_plans(x, [], no_plans(self.mlp, len(np.atleast_2d(x))))]

    def decide_plans(self, x: np.ndarray, boxes: Sequence[Box3D], plans: np.ndarray) -> list[Decision]:
        """The decision per row of (N, F) features: the best of the 6 moves and the (N, P) plan
        depths (nan = none; P may be 0) if its predicted gain clears the margin (choose_plans)."""
        return choose_plans(self.mlp, x, boxes, plans, np.full(len(np.atleast_2d(x)), self.margin), self.plan_range)


def choose_plans(
    mlp: MLP, x: np.ndarray, boxes: Sequence[Box3D], plans: np.ndarray, margins: np.ndarray, plan_range: float
) -> list[Decision]:
    """Per row of (N, F) features: the best of the 6 moves and the (N, P) plan depths (nan = none;
    P may be 0), or ok unless its predicted gain clears the row's margin of (N,) `margins`; a plan
    carries its depth and the token of its move. A plan, whose move has no bound, is offered only to
    a box inside the head's training range (within plan_range sd, MLP.inside): a box outside it keeps
    the fixed steps."""
    z = mlp.standardise(x)  # (N, F)
    g = mlp.forward(z)  # (N, 6 + P)
    offered = np.isfinite(plans) & within(z, plan_range)[:, None]  # (N, P)
    g[:, 6:] = np.where(offered, g[:, 6:], -np.inf)
    out = []
    for i, j in enumerate(np.argmax(g, axis=1)):
        if g[i, j] <= margins[i]:
            out.append(Decision(OK))
        elif j < 6:
            out.append(Decision(MOVES[j]))
        else:
            d = float(plans[i, j - 6])
            out.append(Decision(target_action((boxes[i].depth - d) / boxes[i].s_obj), depth=d))
    return out


@dataclass
class GainHeadModel:
    fusion: FusionModel
    datasets: dict[str, DatasetGainHead] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    plans: tuple[str, ...] = ()  # scene plans scored beside the 6 moves (PLANS); () = the paper's steps only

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
            **({"plans": list(self.plans)} if self.plans else {}),
        }

    @classmethod
    def load(cls, path: str | Path) -> GainHeadModel:
        path = Path(path)
        raw = read_model_json(path, "gain-head model", "train_gain_head")
        if not isinstance(raw, dict) or raw.get("kind") != "gain-head" or raw.get("features") != list(FEATURES):
            raise DataError(path, None, f"not a gain-head model with features {list(FEATURES)}")
        plans = tuple(raw.get("plans", []))
        if any(p not in PLANS for p in plans):
            raise DataError(path, "plans", f"unknown scene plans {list(plans)}; known: {list(PLANS)}")
        out = {}
        for name, d in raw["datasets"].items():
            try:
                m = d.get("margin")
                out[name] = DatasetGainHead(MLP.from_json(d), NEVER if m is None else float(m))
            except (TypeError, ValueError, KeyError) as e:
                raise DataError(path, f"datasets.{name}", f"invalid gain head: {e}") from None
            if out[name].mlp.layers[-1][1].shape != (6 + len(plans),):
                raise DataError(path, f"datasets.{name}", f"the head's outputs are not 6 moves + plans {list(plans)}")
        return cls(FusionModel.from_json(raw["fusion"], path), out, raw.get("info", {}), plans)


@dataclass(frozen=True)
class SceneContext:
    """What prepare_image leaves on an object for its later calls: its leave-one-out ground hint."""

    hint: object | None  # refine.scene.GroundHint, or None when the plane gave this box no opinion


class GainHeadDecider:
    """Per call: the features of the current box (ground hint fixed per image) -> best action or ok."""

    name = "gain-head"
    plans_name = "gain-head-plans"  # the backend name of a head that scores scene plans
    needs_image = False  # non-visual: the loop renders nothing for it

    def __init__(self, model: str | Path | GainHeadModel):
        self.model = model if isinstance(model, GainHeadModel) else GainHeadModel.load(model)
        if self.model.plans:  # its own row everywhere: it changes the step contract
            self.name = self.plans_name

    def prepare_image(self, objects: Sequence) -> None:
        """Fit the image's ground plane (leave-one-out) once; each object keeps its hint in .scene."""
        for o in objects:
            o.scene = None
        for o, h in object_hints(self.model.fusion.for_dataset(objects[0].dataset), objects):
            o.scene = SceneContext(h)

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        return self.decisions(queries)

    def actions(self, queries: Sequence[Query]) -> list[Action]:
        return [d.action for d in self.decisions(queries)]

    def decisions(self, queries: Sequence[Query]) -> list[Decision]:
        out = [Decision(OK)] * len(queries)
        by_ds: dict[str, list[int]] = {}
        for i, q in enumerate(queries):
            head = self.model.datasets.get(q.dataset)
            if q.scene is not None and head is not None and head.margin != NEVER:
                by_ds.setdefault(q.dataset, []).append(i)
        for name, rows in by_ds.items():
            cal = self.model.fusion.for_dataset(name)
            qs = [queries[i] for i in rows]
            X = np.stack([query_features(q, cal) for q in qs])  # (n, F)
            boxes, hints = [q.box for q in qs], [getattr(q.scene, "hint", None) for q in qs]
            P = plan_depths(self.model.plans, boxes, [q.score for q in qs], hints, cal, [q.category for q in qs])
            for i, dec in zip(rows, self.model.datasets[name].decide_plans(X, boxes, P)):  # P: (n, plans)
                out[i] = dec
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
    "PLANS",
    "action_gains",
    "best_actions",
    "best_candidates",
    "candidate_gains",
    "choose_plans",
    "plan_depth",
    "plan_depths",
    "SceneContext",
    "make_gain_head",
    "moved",
    "no_plans",
    "query_features",
]

"""The iterative refinement loop (paper §3.4, App. "Multi-Turn Inference").

    render current box -> one batched decide() for all active objects -> dd = dir * alpha * s_obj
    -> move along the camera ray -> stop an object on <depth_ok> or at T_max (default 2).

Every attribute but depth (and the ray-consistent x, y) is untouched. `forced_steps=K` runs
exactly K steps with no self-termination (the convergence sweep; an ok decision then moves by 0).
Returns refined boxes and a per-object trace (action and depth per step).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..actions import Direction
from ..geometry.box import Box3D
from ..render import CropTransform, crop_image, render_sample
from .base import Decider, Decision, Query

MIN_DEPTH = 0.1  # metres: a step never moves a box closer than this


@dataclass
class RefineObject:
    """An object to refine: its box, its image's K, its fixed crop and crop transform."""

    box: Box3D
    K: np.ndarray
    crop: np.ndarray | None  # (S, S, 3) RGB, fixed for the whole loop (None until a chunk builds it)
    transform: CropTransform
    box2d: np.ndarray | None = None
    category: str = ""
    gt_depth: float | None = None
    image_size: tuple[int, int] | None = None  # (width, height) of the original image
    score: float | None = None  # the upstream detector's confidence, when it gave one
    dataset: str = ""  # the sub-dataset's name (info.name of its dataset file), for per-dataset calibrations
    plan: float | None = None  # a scene-aware backend's target depth, set by its prepare_image()
    scene: object | None = None  # a scene-aware backend's per-object context (e.g. its ground hint), set likewise


@dataclass
class RefineResult:
    """The refined box and the trace: tokens[t], depths[t] (depths[0] = input depth)."""

    box: Box3D
    tokens: list[str] = field(default_factory=list)
    depths: list[float] = field(default_factory=list)
    exit_step: int = 0  # 1-based call at which <depth_ok> stopped it; 0 = ran to the cap

    @property
    def n_calls(self) -> int:
        return len(self.tokens)


def refine_objects(
    objects: Sequence[RefineObject], decider: Decider, t_max: int = 2, forced_steps: int | None = None
) -> list[RefineResult]:
    """Refine all objects together, one batched decide() per step."""
    steps = t_max if forced_steps is None else forced_steps
    results = [RefineResult(o.box, depths=[o.box.depth]) for o in objects]
    active = list(range(len(objects)))
    render = needs_image(decider)
    for _ in range(steps):
        if not active:
            break
        decisions = decider.decide(make_queries([objects[i] for i in active], [results[i].box for i in active], render))
        active = apply_decisions(objects, results, active, decisions, self_terminate=forced_steps is None)
    return results


def needs_image(decider: Decider) -> bool:
    """False for a backend that never looks at the rendered crop (scene fusion, the regressor,
    geometric fitting): the loop then neither builds crops nor renders for it."""
    return bool(getattr(decider, "needs_image", True))


def make_queries(objects: Sequence[RefineObject], boxes: Sequence[Box3D], render: bool = True) -> list[Query]:
    """One step's queries. The rendered crops are consecutive views of ONE (N, S, S, 3) buffer, so
    that a CNN backend downscales the whole batch without first copying it together
    (decision.codec.stacked_view); crops of unequal shapes are rendered one by one."""
    crops = [o.crop for o in objects]
    same = bool(crops) and all(c is not None and c.shape == crops[0].shape and c.dtype == np.uint8 for c in crops)
    if not render or not same:  # (a missing crop raises in make_query)
        return [make_query(o, b, render) for o, b in zip(objects, boxes)]
    buf = np.empty((len(crops), *crops[0].shape), dtype=np.uint8)  # (N, S, S, 3)
    return [make_query(o, b, out=buf[k]) for k, (o, b) in enumerate(zip(objects, boxes))]


def make_query(obj: RefineObject, box: Box3D, render: bool = True, out: np.ndarray | None = None) -> Query:
    """Render the current box on the object's fixed crop (render=False: no image), into `out` when given."""
    if render and obj.crop is None:
        raise RuntimeError("RefineObject without its crop: build it (crop_image) before the loop renders")
    ground = getattr(obj.scene, "ground", None)  # the ground-overlay backend's plane (backends.overlay)
    image = render_sample(obj.crop, obj.transform, box, obj.K, ground=ground, out=out) if render else None
    return Query(
        image,
        box,
        obj.K,
        obj.transform,
        obj.box2d,
        obj.category,
        obj.gt_depth,
        obj.image_size,
        obj.score,
        obj.dataset,
        obj.plan,
        obj.scene,
    )


def prepare_image(decider: Decider, objects: Sequence[RefineObject]) -> None:
    """Let a scene-aware backend see all objects of ONE image before the loop (the scene-fusion
    backend fits the ground plane from them and sets each object's `plan`); others ignore it."""
    hook = getattr(decider, "prepare_image", None)
    if hook is not None and objects:
        hook(objects)


def refine_images(
    images: Iterable[tuple[np.ndarray, list[tuple[int, RefineObject]]]],
    decider: Decider,
    n: int,
    t_max: int = 2,
    forced_steps: int | None = None,
    chunk: int = 256,
    bar=None,
) -> list[RefineResult]:
    """Refine image by image: `images` yields (rgb, [(index, object), ...]) per image, objects
    without their crops. Each image's objects are prepared together (a scene backend's fit), then
    enter chunks of `chunk` objects; an object's crop is built as it enters a chunk and released
    once it is refined, so at most `chunk` crops are alive whatever the boxes per image. Returns
    the n results by index."""
    results: list[RefineResult | None] = [None] * n
    pending: list[tuple[int, RefineObject]] = []

    def flush() -> None:
        res = refine_objects([o for _, o in pending], decider, t_max=t_max, forced_steps=forced_steps)
        for (i, o), r in zip(pending, res):
            results[i] = r
            o.crop = None
        if bar is not None:
            bar.update(len(pending))
        pending.clear()

    render = needs_image(decider)
    for rgb, objs in images:
        prepare_image(decider, [o for _, o in objs])
        for i, o in objs:
            o.crop = crop_image(rgb, o.transform) if render else None  # (S, S, 3)
            pending.append((i, o))
            if len(pending) >= chunk:
                flush()
    if pending:
        flush()
    return results  # type: ignore[return-value]


def apply_decisions(
    objects: Sequence[RefineObject],
    results: list[RefineResult],
    active: list[int],
    decisions: list[Decision],
    self_terminate: bool,
) -> list[int]:
    """Move each active object by its decision; returns the objects still active."""
    if len(decisions) != len(active):
        raise RuntimeError(f"decider returned {len(decisions)} decisions for {len(active)} queries")
    still = []
    for i, dec in zip(active, decisions):
        res = results[i]
        res.tokens.append(dec.action.tokens)
        res.box = res.box.with_depth(next_depth(res.box, dec))
        res.depths.append(res.box.depth)
        if self_terminate and dec.action.direction is Direction.OK:
            res.exit_step = len(res.tokens)
        else:
            still.append(i)
    return still


def next_depth(box: Box3D, dec: Decision) -> float:
    """d' = d + dir * alpha * s_obj, or the backend's own target depth; never below MIN_DEPTH."""
    d = dec.depth if dec.depth is not None else box.depth + dec.action.depth_delta(box.s_obj)
    return max(float(d), MIN_DEPTH)

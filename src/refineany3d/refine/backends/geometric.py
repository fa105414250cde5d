"""Geometric projection fitting (paper App. A.1), a non-learned baseline.

A one-dimensional search along the box's camera ray (dimensions, yaw and the ray held fixed)
for the depth whose projected cuboid's axis-aligned envelope best matches the object's tight 2D
box by 2D IoU. As a refiner it commits to its argmax at once (Decision.depth = d_fit); its
action for the first-step metrics is the slot action of the move, target_action((d - d_fit) /
s_obj). When that action is <depth_ok> (the fit is within the ok band) the depth is left as it
is (Decision.depth None), so the trace's ok and the written box agree. A second call on the
fitted box finds the same argmax and answers ok.

The search: `steps` depths log-spaced over [lo, hi] x the current depth (candidates with a
corner at or behind the near plane score -1), then a finer log grid between the best one's
neighbours. With the image size known, the envelope is clipped to the image as a tight box is.
The paper's caveat stands: a tight box covers only the visible object, so the fitted depth is
biased whenever the projected cuboid's extent differs from it (eq. "fitting bias").
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ...actions import Direction, target_action
from ...geometry.box import Box3D
from ...geometry.project import NEAR_PLANE
from ..base import Decision, Query

DEFAULT_LO, DEFAULT_HI, DEFAULT_STEPS, REFINE_STEPS = 0.25, 4.0, 512, 64


def envelopes_at(box: Box3D, K: np.ndarray, depths: np.ndarray, image_size: tuple[int, int] | None) -> np.ndarray:
    """Envelopes (D, 4) of the box moved along its ray to each depth (D,); NaN rows where a
    corner is not in front of the near plane."""
    rel = box.corners() - box.center  # (8, 3)
    centers = box.center[None] * (depths / box.depth)[:, None]  # (D, 3)
    pts = centers[:, None, :] + rel[None]  # (D, 8, 3)
    uvw = pts @ np.asarray(K, dtype=np.float64).T  # (D, 8, 3)
    front = pts[..., 2].min(axis=1) > NEAR_PLANE  # (D,)
    uv = uvw[..., :2] / np.where(front[:, None, None], uvw[..., 2:3], 1.0)  # (D, 8, 2)
    env = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)  # (D, 4)
    if image_size is not None:
        w, h = image_size
        env[:, [0, 2]] = np.clip(env[:, [0, 2]], 0.0, w - 1.0)
        env[:, [1, 3]] = np.clip(env[:, [1, 3]], 0.0, h - 1.0)
    env[~front] = np.nan
    return env


def iou_at(box: Box3D, K: np.ndarray, box2d: np.ndarray, depths: np.ndarray, image_size) -> np.ndarray:
    """2D IoU (D,) of the target box with the envelope at each depth; -1 where not in front."""
    env = envelopes_at(box, K, depths, image_size)  # (D, 4)
    x1, y1, x2, y2 = (float(v) for v in box2d)
    iw = np.clip(np.minimum(env[:, 2], x2) - np.maximum(env[:, 0], x1), 0.0, None)  # (D,)
    ih = np.clip(np.minimum(env[:, 3], y2) - np.maximum(env[:, 1], y1), 0.0, None)
    inter = iw * ih
    union = (env[:, 2] - env[:, 0]) * (env[:, 3] - env[:, 1]) + (x2 - x1) * (y2 - y1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
    return np.where(np.isnan(env[:, 0]), -1.0, iou)  # same values as geometry.iou_2d, one target box


def fit_depth(
    box: Box3D,
    K: np.ndarray,
    box2d: np.ndarray,
    image_size: tuple[int, int] | None = None,
    lo: float = DEFAULT_LO,
    hi: float = DEFAULT_HI,
    steps: int = DEFAULT_STEPS,
) -> float:
    """The depth on the box's ray maximising IoU(envelope, box2d); the input depth if nothing overlaps."""
    depths = box.depth * np.geomspace(lo, hi, steps)  # (D,)
    iou = iou_at(box, K, box2d, depths, image_size)
    best = int(np.argmax(iou))
    if iou[best] <= 0:
        return box.depth
    fine = np.geomspace(depths[max(best - 1, 0)], depths[min(best + 1, steps - 1)], REFINE_STEPS)
    return float(fine[int(np.argmax(iou_at(box, K, box2d, fine, image_size)))])


class GeometricFitDecider:
    """Jumps each box to its fitted depth; needs Query.box2d (the tight / detector 2D box)."""

    name = "geometric-fit"
    needs_image = False  # box, K and the 2D box only: the loop renders nothing for it

    def __init__(self, lo: float = DEFAULT_LO, hi: float = DEFAULT_HI, steps: int = DEFAULT_STEPS):
        if not 0 < lo < 1 < hi or steps < 3:
            raise ValueError(f"geometric fit needs 0 < lo < 1 < hi and steps >= 3, got {lo}, {hi}, {steps}")
        self.lo, self.hi, self.steps = lo, hi, steps

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        out = []
        for q in queries:
            if q.box2d is None:
                raise ValueError("geometric fitting needs the object's 2D box (Query.box2d), which this query lacks")
            d_fit = fit_depth(q.box, q.K, q.box2d, q.image_size, self.lo, self.hi, self.steps)
            action = target_action((q.box.depth - d_fit) / q.box.s_obj)
            # <depth_ok> means "leave it": the depth stays (the trace and the output rows agree)
            out.append(Decision(action) if action.direction is Direction.OK else Decision(action, depth=d_fit))
        return out

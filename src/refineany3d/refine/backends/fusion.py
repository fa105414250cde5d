"""`fusion:CALIBRATION.json` and `regressor:MODEL.json`: the scene-aware, non-visual backends
(refineany3d.refine.fusion, refineany3d.refine.regressor).

Before the loop, `prepare_image(objects)` sees every object of one image, fits the ground plane
from their boxes (leave-one-out) and sets each object's `plan` (its fused target depth, or None).
`decide` then answers the move to the plan as the action token of that move with Decision.depth
set (like geometric fitting), and <depth_ok> once the box is there or when there is no plan.
Objects without a score, a 2D box or a dataset calibration simply get no plan.

    make_decider("fusion:models/fusion.json")
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...actions import ALL_ACTIONS, target_action
from ..base import Decision, Query
from ..fusion import FusionModel, target_depths

OK = ALL_ACTIONS[6]


class PlanDecider:
    """A scene-aware backend: plans each object's target depth per image, then moves there once."""

    name = "scene-plan"
    needs_image = False  # non-visual: the loop renders nothing for it

    def plan_image(self, dataset: str, boxes, boxes2d, scores, K, image_size, categories) -> list[float | None]:
        raise NotImplementedError  # pragma: no cover - interface

    def prepare_image(self, objects: Sequence) -> None:
        """Set obj.plan for the objects of ONE image (all of one dataset)."""
        first = objects[0]
        usable = [o for o in objects if o.box2d is not None and o.image_size is not None]
        plans = (
            self.plan_image(
                first.dataset,
                [o.box for o in usable],
                [np.asarray(o.box2d) for o in usable],
                [o.score for o in usable],
                np.asarray(first.K),
                first.image_size,
                [o.category for o in usable],
            )
            if usable
            else []
        )
        for o in objects:
            o.plan = None
        for o, d in zip(usable, plans):
            o.plan = d

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        out = []
        for q in queries:
            if q.plan is None or abs(q.box.depth - q.plan) <= 1e-6 * q.plan:
                out.append(Decision(OK))
            else:
                out.append(Decision(target_action((q.box.depth - q.plan) / q.box.s_obj), depth=q.plan))
        return out


class FusionDecider(PlanDecider):
    """Moves each box to its fused (detector x ground-plane) depth once, then answers ok."""

    name = "scene-fusion"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.model = FusionModel.load(self.path)

    def plan_image(self, dataset, boxes, boxes2d, scores, K, image_size, categories):
        return target_depths(
            self.model.for_dataset(dataset), boxes, boxes2d, scores, K, image_size, categories=categories
        )


class RegressorDecider(PlanDecider):
    """Moves each box by the scene regressor's predicted correction (refine.regressor) once."""

    name = "scene-regressor"

    def __init__(self, path: str | Path):
        from ..regressor import RegressorModel

        self.path = Path(path)
        self.model = RegressorModel.load(self.path)

    def plan_image(self, dataset, boxes, boxes2d, scores, K, image_size, categories):
        from ..regressor import regressor_targets

        return regressor_targets(self.model, dataset, boxes, boxes2d, scores, K, image_size, categories)


def make_fusion(spec: str, threads: int = 2, **_) -> FusionDecider:
    return FusionDecider(spec.split(":", 1)[1])


def make_regressor(spec: str, threads: int = 2, **_) -> RegressorDecider:
    return RegressorDecider(spec.split(":", 1)[1])


__all__ = ["FusionDecider", "PlanDecider", "RegressorDecider", "make_fusion", "make_regressor"]

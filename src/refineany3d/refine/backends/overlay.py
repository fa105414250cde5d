"""`ground:FUSION_JSON,INNER`: an image backend that sees the scene's ground plane drawn on its crop
(issue 12, item 4: the VLM's optional scene overlay).

Per image, before the loop, the plane is fitted robustly from the image's OTHER boxes (leave-one-
out, so that a box never validates itself; the sub-dataset's camera-height / pitch prior of the
scene-fusion calibration FUSION_JSON regularises it, and alone decides for a lone box). Every
render then draws the plane's horizon and drop lines from the current box's four bottom corners
to the plane (render.render_sample's `ground`), under the green wireframe: a box too far away
floats above the road in the picture, one too close sinks into it. The inner backend decides on
that picture; nothing else changes (same tokens, T_max and loop).

    make_decider("ground:models/fusion.json,vlm:models/refiner")
    make_decider("ground:models/fusion.json,models/decision.onnx")   # any image backend

A sub-dataset without a ground prior in the calibration (or an object without its 2D context) is
rendered without the overlay. Inference reads only the detector's boxes, K and the calibration.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ...render import GroundPlane, crop_of
from ..base import Decision, Query
from ..scene import ground_planes


@dataclass(frozen=True)
class GroundOverlay:
    """An object's scene context for the overlay: its image's plane without it."""

    ground: GroundPlane
    n_boxes: int  # boxes the plane was fitted on (0 = the prior alone)


class GroundOverlayDecider:
    """Wraps an image decider; prepare_image sets each object's `.scene` to its GroundOverlay."""

    def __init__(self, inner, fusion) -> None:
        if not getattr(inner, "needs_image", True):
            raise ValueError(f"the ground overlay is drawn on the crop: {inner.name} does not look at images")
        self.inner, self.fusion = inner, fusion
        self.crop = crop_of(inner)  # the inner model's crops
        self.name = f"{inner.name}+ground"

    def prepare_image(self, objects: Sequence) -> None:
        cal = self.fusion.for_dataset(objects[0].dataset)
        for o in objects:
            o.scene = None
        if cal is None:
            return
        for o, fit in zip(objects, ground_planes([o.box for o in objects], cal.prior, cal.rel_sd)):
            o.scene = GroundOverlay(GroundPlane(tuple(float(v) for v in fit.normal), fit.height), fit.n_boxes)

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        return self.inner.decide(queries)

    def describe(self) -> dict:
        inner = self.inner.describe() if hasattr(self.inner, "describe") else {"name": self.inner.name}
        return {**inner, "name": self.name, "overlay": "ground (horizon + drop lines)"}


def make_ground_overlay(spec: str, threads: int = 2, seed: int = 0, **_) -> GroundOverlayDecider:
    """`ground:<fusion.json>,<inner spec>`."""
    from ..fusion import FusionModel
    from .registry import BackendError, make_decider

    target = spec.split(":", 1)[1] if ":" in spec else ""
    fusion_path, _, inner = target.partition(",")
    if not fusion_path or not inner:
        raise BackendError(f"{spec!r}: write ground:<fusion calibration JSON>,<image backend spec>")
    return GroundOverlayDecider(make_decider(inner, threads=threads, seed=seed), FusionModel.load(fusion_path))


__all__ = ["GroundOverlay", "GroundOverlayDecider", "make_ground_overlay"]

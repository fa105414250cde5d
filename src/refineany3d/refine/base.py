"""The decision-backend interface: `decide(queries) -> [Decision]`, batched.

A `Query` is what a backend may look at for one object at one step: the rendered crop (the
shared render function's output: the object's fixed 336x336 crop with the current box's green
wireframe) plus the geometric context. Image models (the VLM, the CNN/ONNX decision model) use
only `image`; geometric projection fitting uses the box, K and the 2D box; the oracle (tests
only) uses the GT depth. A `Decision` is an Action, or, for a backend that jumps straight to a
depth (geometric fitting's argmax), also the absolute depth to move to.

The refinement loop, the Refine3D benchmark and the reports never know which backend they run;
every output records `Decider.name`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..actions import Action
from ..geometry.box import Box3D
from ..render import CropTransform


@dataclass(frozen=True)
class Query:
    """One object at one refinement step."""

    image: np.ndarray | None  # (S, S, 3) RGB uint8, the rendered crop (None for a backend with needs_image = False)
    box: Box3D  # the current box
    K: np.ndarray  # (3, 3) the image's intrinsics
    transform: CropTransform  # image -> crop pixels
    box2d: np.ndarray | None = None  # (4,) tight 2D box in image pixels, when known
    category: str = ""
    gt_depth: float | None = None  # only the oracle backend may read this
    image_size: tuple[int, int] | None = None  # (width, height) of the original image, when known
    score: float | None = None  # the upstream detector's confidence, when known
    dataset: str = ""  # the sub-dataset's name, when known
    plan: float | None = None  # a scene-aware backend's own target depth (set by its prepare_image)
    scene: object | None = None  # a scene-aware backend's per-object context (set by its prepare_image)


@dataclass(frozen=True)
class Decision:
    """An action; `depth` set when the backend names the target depth itself."""

    action: Action
    depth: float | None = None


@runtime_checkable
class Decider(Protocol):
    """A decision backend. `name` identifies it in every metrics file and trace."""

    name: str

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        """One decision per query, same order; batched for throughput."""
        ...

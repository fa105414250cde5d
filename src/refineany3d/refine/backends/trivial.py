"""Trivial baselines for the Refine3D tables: always-ok and a seeded random guess.

Neither looks at the image. always-ok never moves a box (DirAcc = the share of ok targets);
random draws the direction uniformly from {closer, ok, farther} and, unless ok, the magnitude
uniformly from {small, medium, large} (expected DirAcc 33.3 %, FullAcc 18.5 % on the
stratified slots), from its own seeded generator, so a run is reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ...actions import Action, Direction, Magnitude
from ..base import Decision, Query

OK = Action(Direction.OK)


class AlwaysOkDecider:
    """Answers <depth_ok> for every query."""

    name = "always-ok"

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        return [Decision(OK) for _ in queries]


class RandomDecider:
    """Uniform direction, then uniform magnitude; seeded."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        d = self.rng.integers(-1, 2, size=len(queries))
        m = self.rng.integers(0, 3, size=len(queries))
        return [Decision(OK if di == 0 else Action(Direction(int(di)), Magnitude(int(mi)))) for di, mi in zip(d, m)]

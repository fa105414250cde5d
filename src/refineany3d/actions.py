"""The action vocabulary: direction and magnitude tokens, the 9 perturbation slots, the step sizes.

Direction tokens move the box along its camera ray: closer (-1), ok (0), farther (+1). Magnitude
tokens scale the object size s_obj = (w + h + l) / 3: small 0.20, medium 0.55, large 1.10 (the
bucket midpoints of the perturbation schedule; large represents the open tail). Seven valid
actions: the six direction+magnitude pairs and `<depth_ok>` alone.

Perturbation slots (paper Tab. "Perturbation sampling schedule"): a sample shifts the GT depth by
dz = r * s_obj, r uniform in the slot's range; +dz means the box is too far, so the corrective
action is closer.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


class Direction(IntEnum):
    """Corrective direction: the sign of the depth change the model asks for."""

    CLOSER = -1
    OK = 0
    FARTHER = 1

    @property
    def token(self) -> str:
        return DIRECTION_TOKENS[self]


class Magnitude(IntEnum):
    """Step size index; NONE goes with <depth_ok>."""

    NONE = -1
    SMALL = 0
    MEDIUM = 1
    LARGE = 2

    @property
    def token(self) -> str:
        return MAGNITUDE_TOKENS[self]

    @property
    def alpha(self) -> float:
        """Step in units of s_obj."""
        return 0.0 if self is Magnitude.NONE else STEP_ALPHA[int(self)]


DIRECTION_TOKENS = {
    Direction.CLOSER: "<depth_closer>",
    Direction.OK: "<depth_ok>",
    Direction.FARTHER: "<depth_farther>",
}
MAGNITUDE_TOKENS = {Magnitude.SMALL: "<step_small>", Magnitude.MEDIUM: "<step_medium>", Magnitude.LARGE: "<step_large>"}
ACTION_TOKENS = tuple(DIRECTION_TOKENS.values()) + tuple(MAGNITUDE_TOKENS.values())  # the 6 new tokens
STEP_ALPHA = (0.20, 0.55, 1.10)


@dataclass(frozen=True)
class Action:
    """One decision: a direction and (unless ok) a magnitude."""

    direction: Direction
    magnitude: Magnitude = Magnitude.NONE

    def __post_init__(self) -> None:
        if (self.direction is Direction.OK) != (self.magnitude is Magnitude.NONE):
            raise ValueError(
                f"invalid action {self.direction.name}/{self.magnitude.name}: "
                "<depth_ok> takes no magnitude, closer/farther need one"
            )

    @property
    def tokens(self) -> str:
        """'<depth_closer><step_small>' or '<depth_ok>'."""
        return self.direction.token + ("" if self.magnitude is Magnitude.NONE else self.magnitude.token)

    def depth_delta(self, s_obj: float) -> float:
        """Signed depth change dd = dir * alpha * s_obj (metres)."""
        return float(int(self.direction) * self.magnitude.alpha * s_obj)

    @property
    def index(self) -> int:
        """0..6: the six pairs in slot order (closer s/m/l, farther s/m/l), then ok = 6."""
        if self.direction is Direction.OK:
            return 6
        return (0 if self.direction is Direction.CLOSER else 3) + int(self.magnitude)


ALL_ACTIONS = tuple(
    [Action(Direction.CLOSER, m) for m in (Magnitude.SMALL, Magnitude.MEDIUM, Magnitude.LARGE)]
    + [Action(Direction.FARTHER, m) for m in (Magnitude.SMALL, Magnitude.MEDIUM, Magnitude.LARGE)]
    + [Action(Direction.OK)]
)


def action_line(action: Action) -> str:
    """The canonical last line of every CoT target: 'Action: <depth_closer><step_medium>'."""
    return f"Action: {action.tokens}"


def parse_action_line(text: str) -> Action:
    """The action of the last 'Action:' line of a generated answer; ValueError when absent/invalid."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip().startswith("Action:")]
    if not lines:
        raise ValueError("no 'Action:' line in the answer")
    body = lines[-1][len("Action:") :].replace(" ", "")
    for a in ALL_ACTIONS:
        if body == a.tokens:
            return a
    raise ValueError(f"invalid action line {lines[-1]!r}")


@dataclass(frozen=True)
class Slot:
    """One perturbation slot: r drawn uniformly in [lo, hi] (half-openness per the paper's table)."""

    index: int
    action: Action
    lo: float
    hi: float


SLOTS = (
    Slot(0, ALL_ACTIONS[0], 0.10, 0.30),
    Slot(1, ALL_ACTIONS[1], 0.30, 0.80),
    Slot(2, ALL_ACTIONS[2], 0.80, 1.50),
    Slot(3, ALL_ACTIONS[3], -0.30, -0.10),
    Slot(4, ALL_ACTIONS[4], -0.80, -0.30),
    Slot(5, ALL_ACTIONS[5], -1.50, -0.80),
    Slot(6, ALL_ACTIONS[6], 0.0, 0.0),
    Slot(7, ALL_ACTIONS[6], 0.0, 0.10),
    Slot(8, ALL_ACTIONS[6], -0.10, 0.0),
)


def sample_ratio(slot: Slot, rng: np.random.Generator) -> float:
    """r for a slot: 0 for slot 6, else uniform; open ends of the paper's ranges are excluded."""
    if slot.lo == slot.hi:
        return 0.0
    while True:
        r = float(rng.uniform(slot.lo, slot.hi))
        if target_action(r) == slot.action:
            return r


def target_action(r: float) -> Action:
    """The corrective action for a sample whose box was shifted by r * s_obj (+ = too far)."""
    a = abs(r)
    if a < 0.10:
        return ALL_ACTIONS[6]
    base = 0 if r > 0 else 3
    return ALL_ACTIONS[base + (0 if a < 0.30 else 1 if a < 0.80 else 2)]

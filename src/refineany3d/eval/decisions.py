"""The metrics of one decision step: DirAcc / FullAcc and the confusion matrices of actions
against their targets (paper §5.1). They sit on the package's low floor (actions only), so
that the Refine3D benchmark, the decision model's training and export, and the closed-set
shift study all read one definition without importing each other."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..actions import ALL_ACTIONS, Action, Direction

DIRECTION_ORDER = (Direction.CLOSER, Direction.OK, Direction.FARTHER)
ACTION_LABELS = [
    a.direction.name.lower() + ("" if a.direction is Direction.OK else "/" + a.magnitude.name.lower())
    for a in ALL_ACTIONS
]  # closer/small ... farther/large, ok
TOKEN_TO_ACTION = {a.tokens: a for a in ALL_ACTIONS}


def first_step_metrics(pred: Sequence[Action], target: Sequence[Action]) -> dict:
    """DirAcc / FullAcc (%) and confusion matrices of first-step actions against targets."""
    if len(pred) != len(target):
        raise ValueError(f"{len(pred)} predictions for {len(target)} targets")
    n = len(target)
    conf = np.zeros((7, 7), dtype=np.int64)
    for p, t in zip(pred, target):
        conf[t.index, p.index] += 1
    d_index = {d: i for i, d in enumerate(DIRECTION_ORDER)}
    conf_dir = np.zeros((3, 3), dtype=np.int64)
    for p, t in zip(pred, target):
        conf_dir[d_index[t.direction], d_index[p.direction]] += 1
    return {
        "DirAcc": round(100.0 * float(np.trace(conf_dir)) / max(n, 1), 2),
        "FullAcc": round(100.0 * float(np.trace(conf)) / max(n, 1), 2),
        "n": n,
        "confusion_action": conf.tolist(),
        "confusion_direction": conf_dir.tolist(),
    }


__all__ = ["ACTION_LABELS", "DIRECTION_ORDER", "TOKEN_TO_ACTION", "first_step_metrics"]

"""The oracle backend (tests only): it reads the GT depth the query carries.

It answers the slot action of the current error, target_action((d - d*) / s_obj), and jumps
straight to d* (Decision.depth), so on Refine3D it must score DirAcc = FullAcc = 100 and
DepthErr = 0: a check of the benchmark's bookkeeping, never a result.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...actions import target_action
from ..base import Decision, Query


class OracleDecider:
    name = "oracle"

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        out = []
        for q in queries:
            if q.gt_depth is None:
                raise ValueError("the oracle backend needs Query.gt_depth (it is for tests on GT-derived samples)")
            out.append(Decision(target_action((q.box.depth - q.gt_depth) / q.box.s_obj), depth=float(q.gt_depth)))
        return out

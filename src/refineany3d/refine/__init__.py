"""Iterative depth refinement: one loop for every decision backend (refine.loop), the backend
interface (refine.base) and the backends (refine.backends)."""

from .base import Decider, Decision, Query
from .loop import RefineObject, RefineResult, refine_objects

__all__ = ["Decider", "Decision", "Query", "RefineObject", "RefineResult", "refine_objects"]

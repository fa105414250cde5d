"""Evaluators: Omni3D AP3D (`evaluate_omni3d`) and the official KITTI AP (`evaluate_kitti`).

See docs/evaluation.md for the exact rules, the reference code they follow and the deviations.
Names are imported lazily, so `refineany3d.cli` can register `eval` without loading numba.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "evaluate_omni3d": "omni3d",
    "evaluate_omni3d_files": "omni3d",
    "DEFAULT_GROUPS": "omni3d_rules",
    "Omni3DEvalParams": "omni3d_rules",
    "Omni3DFilter": "omni3d_rules",
    "eval_box2d": "omni3d_rules",
    "is_ignore": "omni3d_rules",
    "KittiEvalParams": "kitti",
    "evaluate_kitti": "kitti",
    "evaluate_kitti_folders": "kitti",
    "read_kitti_folders": "kitti",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)

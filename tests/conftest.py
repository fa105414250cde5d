"""Shared fixtures. Real data lives beside the checkout in ../shared/data/real (override with
REFINEANY3D_REAL_DATA); tests that need it skip with that reason when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("REFINEANY3D_REAL_DATA", REPO.parent / "shared" / "data" / "real"))
KITTI_ROOTS = {
    "pr653": REAL / "kitti_openpcdet_pr653" / "data" / "kitti",
    "mmdet3d": REAL / "kitti_reconstructed_from_mmdet3d",
}
POINTGNN = REAL / "kitti_pointgnn_results" / "results" / "data"


@pytest.fixture(scope="session")
def kitti_roots() -> dict[str, Path]:
    missing = [str(p) for p in KITTI_ROOTS.values() if not (p / "training" / "label_2").is_dir()]
    if missing:
        pytest.skip(f"real KITTI frames not found at {missing} (set REFINEANY3D_REAL_DATA)")
    return KITTI_ROOTS


@pytest.fixture(scope="session")
def pointgnn_dir() -> Path:
    if not POINTGNN.is_dir():
        pytest.skip(f"Point-GNN results not found at {POINTGNN}")
    return POINTGNN

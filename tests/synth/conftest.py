"""Fixtures of the synth tests: one tiny generated dataset per session (160 x 120, 12 scenes per
sub-dataset, 2 novel-camera scenes per scale), generated with 2 worker processes."""

from __future__ import annotations

from pathlib import Path

import pytest

from refineany3d.synth import generate, resolve_preset


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth_tiny")
    generate(root, resolve_preset("tiny"), seed=3, workers=2, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_datasets(tiny_root) -> dict:
    from refineany3d.io import load_omni3d

    return {p.stem: load_omni3d(p, image_root=tiny_root) for p in sorted((tiny_root / "Omni3D").glob("*.json"))}

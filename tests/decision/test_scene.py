"""The scene inputs of a decision query (refineany3d.decision.scene) and their plumbing."""

from __future__ import annotations

import numpy as np
import pytest

from refineany3d.decision.scene import SCENE_FEATURES, relative_scene, scene_matrix, unavailable


def raw(d_fused=22.0, d0=20.0, row=21.0, center=None) -> np.ndarray:
    r = unavailable()
    r[[0, 1, 2]] = 1.0, np.log(d_fused), np.log(d0)
    r[3:6] = 1.0, np.log(row), 0.05
    if center is not None:
        r[6:9] = 1.0, np.log(center), 0.2
    r[9:] = 0.3, 0.1, 0.25
    return r


def test_relative_features_are_log_ratios_to_the_judged_depth():
    f = relative_scene(raw(), 20.0)
    assert f.dtype == np.float32 and f.shape == (len(SCENE_FEATURES),)
    assert (
        f[1] == pytest.approx(np.log(22 / 20)) and f[2] == pytest.approx(0.0) and f[4] == pytest.approx(np.log(21 / 20))
    )
    assert f[6] == f[7] == f[8] == 0.0  # no center opinion: its slots stay 0
    moved = relative_scene(raw(), 22.0)  # the second call, after a move to 22 m
    assert moved[1] == pytest.approx(0.0, abs=1e-6) and moved[2] == pytest.approx(np.log(20 / 22))
    assert moved[5] == f[5] and moved[9] == f[9]  # sds and the detector's scale do not depend on the depth


def test_no_scene_reads_all_zeros():
    assert not relative_scene(None, 10.0).any() and not relative_scene(unavailable(), 10.0).any()
    m = scene_matrix([raw(), None], [20.0, 5.0])
    assert m.shape == (2, len(SCENE_FEATURES)) and not m[1].any() and m[0, 0] == 1.0
    assert scene_matrix([], []).shape == (0, len(SCENE_FEATURES))


def test_tables_without_a_scene_join_scene_tables_as_unavailable(tmp_path):
    from dataclasses import replace

    from refineany3d.decision.data import SampleTable, concat_tables, row_context

    n = 2
    base = SampleTable(
        np.array(["a", "b"], dtype=object), np.arange(n), np.zeros(n, int), np.zeros(n), np.zeros(n, int),
        -np.ones(n, int), np.array(["x.jpg"] * n, dtype=object), np.tile([0.0, 0.0, 1.0, 96], (n, 1)),
        np.tile([100.0, 0, 48, 0, 100, 48, 0, 0, 1], (n, 1)), np.tile([0.0, 0.0, 20.0], (n, 1)),
        np.ones((n, 3)), np.tile(np.eye(3).ravel(), (n, 1)), np.array(["train"] * n, dtype=object), tmp_path,
    )  # fmt: skip
    extra = replace(base, scene=np.stack([raw(), raw()]))
    both = concat_tables(base, extra)
    assert both.scene.shape == (4, len(SCENE_FEATURES)) and not both.scene[:2].any() and both.scene[2:].any()
    assert len(row_context(both, 0)) == 6 and len(row_context(both, 3, scene=True)) == 6 + len(SCENE_FEATURES)
    assert not row_context(both, 0, scene=True)[6:].any()
    assert both.subset(np.array([3])).scene.shape == (1, len(SCENE_FEATURES))


def test_a_model_that_reads_the_scene_needs_its_calibration(tmp_path):
    from refineany3d.decision.context import CONTEXT_FEATURES
    from refineany3d.errors import DataError
    from refineany3d.refine.backends.cnn import check_context, scene_fusion

    names = check_context(tmp_path, list(CONTEXT_FEATURES) + list(SCENE_FEATURES))
    assert scene_fusion(tmp_path, check_context(tmp_path, list(CONTEXT_FEATURES)), None) is None
    with pytest.raises(DataError, match="scene_calibration"):
        scene_fusion(tmp_path, names, None)
    with pytest.raises(DataError, match="reads context"):
        check_context(tmp_path, list(SCENE_FEATURES))
    with pytest.raises(ValueError, match="need decision.context"):
        from refineany3d.config import DecisionConfig
        from refineany3d.decision.train import train_decision

        train_decision(DecisionConfig(), tmp_path / "none.parquet", tmp_path, scene=True)

"""refine.gainhead: exact per-action IoU gains, the MLP's file format and the decision rule."""

from __future__ import annotations

import json

import numpy as np
import pytest

from refineany3d.actions import ALL_ACTIONS, Direction, Magnitude
from refineany3d.errors import DataError
from refineany3d.geometry import Box3D
from refineany3d.geometry.box import rotation_y
from refineany3d.refine.base import Decision
from refineany3d.refine.fusion import NEVER, FusionModel
from refineany3d.refine.gainhead import (
    MLP,
    MOVES,
    OK,
    DatasetGainHead,
    GainHeadModel,
    action_gains,
    best_actions,
    moved,
)
from refineany3d.refine.loop import next_depth
from refineany3d.refine.regressor import FEATURES

GT = Box3D(np.array([1.0, 1.2, 15.0]), np.array([1.8, 1.5, 4.2]), rotation_y(0.3))


def test_moved_is_the_loops_own_step():
    for a in ALL_ACTIONS:
        assert moved(GT, a).depth == pytest.approx(next_depth(GT, Decision(a)))


def test_gains_are_exact_iou_changes_and_the_best_action_undoes_the_error():
    s = GT.s_obj
    too_far = GT.with_depth(GT.depth + 0.55 * s)  # the medium step exactly
    g = action_gains([too_far, GT], [GT, GT])  # (2, 7)
    assert g.shape == (2, 7) and np.all(g[:, 6] == 0)
    closer_medium = [a for a in MOVES if a.direction is Direction.CLOSER and a.magnitude is Magnitude.MEDIUM][0]
    assert best_actions(g)[0] == closer_medium
    assert g[0, closer_medium.index] > 0.3  # back to IoU 1 from well below it
    assert np.all(g[1, :6] < 0) and best_actions(g)[1] == OK  # at GT every move loses


def one_layer_head(weights: np.ndarray, bias: np.ndarray) -> MLP:
    """A linear 'MLP' (no hidden layer): gains = x @ W + b, unit standardisation."""
    F = len(FEATURES)
    return MLP(np.zeros(F), np.ones(F), [(weights, bias)])


def test_the_decision_is_the_best_move_only_when_it_clears_the_margin():
    W = np.zeros((len(FEATURES), 6))
    W[1, 0] = 1.0  # feature 1 ("fused_move") drives the closer-small gain
    head = DatasetGainHead(one_layer_head(W, np.zeros(6)), margin=0.02)
    X = np.zeros((3, len(FEATURES)))
    X[:, 1] = [0.05, 0.01, -0.5]
    assert head.decide(X) == [MOVES[0], OK, OK]
    head.margin = NEVER
    assert head.decide(X) == [OK, OK, OK]


def test_the_model_round_trips_and_a_bad_file_names_itself(tmp_path):
    W = np.arange(len(FEATURES) * 6, dtype=float).reshape(len(FEATURES), 6) / 100
    model = GainHeadModel(
        FusionModel(),
        {
            "A": DatasetGainHead(one_layer_head(W, np.ones(6)), 0.01),
            "B": DatasetGainHead(one_layer_head(W, np.zeros(6)), NEVER),
        },
    )
    path = tmp_path / "g.json"
    path.write_text(json.dumps(model.to_json()))
    back = GainHeadModel.load(path)
    x = np.linspace(-1, 1, len(FEATURES))
    assert np.allclose(back.datasets["A"].mlp(x), model.datasets["A"].mlp(x))
    assert back.datasets["A"].margin == 0.01 and back.datasets["B"].margin == NEVER
    raw = model.to_json()
    raw["features"] = ["bias"]
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="g.json.*gain-head"):
        GainHeadModel.load(path)
    raw = model.to_json()
    del raw["datasets"]["A"]["layers"]
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="datasets.A"):
        GainHeadModel.load(path)
    with pytest.raises(DataError, match="train_gain_head"):
        GainHeadModel.load(tmp_path / "missing.json")


def test_an_input_unlike_any_training_box_is_not_extrapolated():
    W = np.ones((len(FEATURES), 6))
    mlp = one_layer_head(W, np.zeros(6))
    far = np.full(len(FEATURES), 1e12)
    assert np.all(mlp(far) == 1.0) and np.all(mlp(-far) == -1.0)  # inputs clipped at Z_CLIP sd, gains to [-1, 1]

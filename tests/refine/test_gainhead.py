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
from refineany3d.refine.fusion import NEVER, DatasetFusion, FusionModel
from refineany3d.refine.gainhead import (
    MLP,
    MOVES,
    OK,
    PLANS,
    Z_CLIP,
    DatasetGainHead,
    GainHeadModel,
    action_gains,
    best_actions,
    best_candidates,
    candidate_gains,
    moved,
    plan_depth,
    plan_depths,
)
from refineany3d.refine.loop import next_depth
from refineany3d.refine.regressor import FEATURES
from refineany3d.refine.scene import GroundHint, GroundPrior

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


CAL = DatasetFusion(GroundPrior(1.6, 0.1), row_bias=0.1, center_bias=-0.05, shrink=0.5)
HINT = GroundHint(row=17.0, row_sd=0.05, center=16.0, center_sd=0.05, n_boxes=4, chi2_dof=1.0)


def test_scene_plans_are_the_fusions_move_and_the_bias_corrected_ground_opinions():
    fused = plan_depth("fused", GT, 0.7, HINT, CAL)
    assert fused == pytest.approx(GT.depth * np.exp(CAL.fused_log_move(GT.depth, 0.7, HINT)))
    assert plan_depth("row", GT, 0.7, HINT, CAL) == pytest.approx(17.0 * np.exp(-0.1))
    assert plan_depth("center", GT, 0.7, HINT, CAL) == pytest.approx(16.0 * np.exp(0.05))
    near = GroundHint(row=GT.depth + 0.05 * GT.s_obj, row_sd=0.05, center=None, center_sd=None, n_boxes=4, chi2_dof=1)
    no_bias = DatasetFusion(GroundPrior(1.6, 0.1))
    assert np.isnan(plan_depth("row", GT, 0.7, near, no_bias))  # inside the ok band: no plan
    assert np.isnan(plan_depth("center", GT, 0.7, near, no_bias))  # no opinion: no plan
    assert np.isnan(plan_depth("fused", GT, 0.7, None, CAL))
    with pytest.raises(ValueError, match="unknown scene plan"):
        plan_depth("lidar", GT, 0.7, HINT, CAL)
    P = plan_depths(PLANS, [GT, GT], [0.7, 0.7], [HINT, None], CAL, ["", ""])
    assert P.shape == (2, 3) and np.all(np.isfinite(P[0])) and np.all(np.isnan(P[1]))


def test_a_plans_gain_is_the_iou_change_of_moving_to_its_depth():
    too_far = GT.with_depth(GT.depth + 0.5)
    plans = np.array([[GT.depth, np.nan], [GT.depth + 0.25, GT.depth - 9.0]])  # (2, P)
    g = action_gains([too_far, too_far], [GT, GT], plans)  # (2, 7 + 2)
    assert g.shape == (2, 9) and np.allclose(g[:, :7], action_gains([too_far, too_far], [GT, GT]))
    assert g[0, 7] > 0.2 and np.isnan(g[0, 8])  # back to GT: IoU 1
    assert 0 < g[1, 7] < g[0, 7] and g[1, 8] < 0
    C = candidate_gains(g)  # (2, 6 + 2)
    assert C.shape == (2, 8) and best_candidates(C)[0] == 6  # straight back to GT beats every fixed step
    assert list(best_candidates(np.full((1, 8), -0.1))) == [-1]  # nothing gains: ok


def test_a_chosen_plan_carries_its_depth_and_the_token_of_its_move():
    W = np.zeros((len(FEATURES), 7))
    b = np.array([0.01, 0, 0, 0, 0, 0, 0.05])  # the plan beats every move; closer-small next
    head = DatasetGainHead(one_layer_head(W, b), margin=0.02)
    X = np.zeros((2, len(FEATURES)))
    plans = np.array([[GT.depth - 0.5 * GT.s_obj], [np.nan]])
    decs = head.decide_plans(X, [GT, GT], plans)
    assert decs[0].depth == pytest.approx(GT.depth - 0.5 * GT.s_obj)
    assert decs[0].action.direction is Direction.CLOSER and decs[0].action.magnitude is Magnitude.MEDIUM
    assert decs[1] == Decision(OK)  # no plan, and the best move (0.01) is under the margin
    assert next_depth(GT, decs[0]) == pytest.approx(decs[0].depth)


def test_a_plan_is_offered_only_to_a_box_inside_the_training_range():
    W = np.zeros((len(FEATURES), 7))
    b = np.array([0.03, 0, 0, 0, 0, 0, 0.05])  # the plan beats every move; closer-small next
    head = DatasetGainHead(one_layer_head(W, b), margin=0.02)
    X = np.zeros((2, len(FEATURES)))
    X[1, FEATURES.index("row_log_diff")] = Z_CLIP + 0.5  # a ground opinion unlike any training box's
    plans = np.full((2, 1), GT.depth - 0.5 * GT.s_obj)
    assert list(head.mlp.inside(X)) == [True, False]
    decs = head.decide_plans(X, [GT, GT], plans)
    assert decs[0].depth == pytest.approx(plans[0, 0])
    assert decs[1].depth is None and decs[1].action is MOVES[0]  # the box outside keeps the fixed steps
    X[1] = -Z_CLIP  # on the edge is inside
    assert head.mlp.inside(X).all()


def test_a_model_with_plans_round_trips_and_its_width_is_checked(tmp_path):
    W = np.zeros((len(FEATURES), 7))
    model = GainHeadModel(FusionModel(), {"A": DatasetGainHead(one_layer_head(W, np.ones(7)), 0.01)}, plans=("fused",))
    path = tmp_path / "g.json"
    path.write_text(json.dumps(model.to_json()))
    assert GainHeadModel.load(path).plans == ("fused",)
    raw = model.to_json()
    raw["plans"] = ["fused", "row"]
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="datasets.A.*plans"):
        GainHeadModel.load(path)
    raw["plans"] = ["sonar"]
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="unknown scene plans"):
        GainHeadModel.load(path)

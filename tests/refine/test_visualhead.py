"""refine.visualhead: the file format, the two margins, and the decider on a real (tiny) ONNX CNN in the loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from refineany3d.decision.export import onnx_bytes
from refineany3d.decision.model import Arch, DecisionCNN
from refineany3d.errors import DataError
from refineany3d.geometry import Box3D, Camera, projected_envelope, rotation_y
from refineany3d.refine import RefineObject, refine_objects
from refineany3d.refine.backends import make_decider
from refineany3d.refine.fusion import NEVER, DatasetFusion, FusionModel
from refineany3d.refine.gainhead import MLP, MOVES, OK
from refineany3d.refine.loop import make_query, prepare_image
from refineany3d.refine.regressor import FEATURES
from refineany3d.refine.scene import GroundPrior
from refineany3d.refine.visualhead import (
    ALL_FEATURES,
    VISUAL_FEATURES,
    VisualDatasetHead,
    VisualGainHeadDecider,
    VisualGainHeadModel,
    cnn_probs,
)
from refineany3d.render import CropTransform, crop_image

K = np.array([[720.0, 0, 620], [0, 720.0, 180], [0, 0, 1]])
CAM = Camera(K, 1242, 375)
F = len(ALL_FEATURES)


@pytest.fixture(scope="module")
def cnn_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("cnn")
    model = DecisionCNN(Arch(64, (8, 8, 16), 32)).eval()
    (d / "decision.onnx").write_bytes(onnx_bytes(model, 18, {"input_size": "64"}))
    return d / "decision.onnx"


def linear_head(W: np.ndarray, b: np.ndarray | None = None) -> MLP:
    return MLP(np.zeros(F), np.ones(F), [(W, np.zeros(6) if b is None else b)])


def fusion() -> FusionModel:
    return FusionModel({"SynthStreet": DatasetFusion(GroundPrior(1.6, 0.1))})


def street_objects(score: float | None, n: int = 4) -> list[RefineObject]:
    rgb = np.random.default_rng(0).integers(0, 255, (375, 1242, 3), dtype=np.uint8)
    out = []
    for k in range(n):
        gt = Box3D([-4.0 + 2.5 * k, 1.0, 12.0 + 4 * k], [1.7, 1.5, 4.1], rotation_y(0.2 * k))
        env = projected_envelope(gt, CAM)
        t = CropTransform.around_box(env)
        box = gt.shifted_depth(0.3 * gt.s_obj)
        out.append(RefineObject(box, K, crop_image(rgb, t), t, env, "car", None, (1242, 375), score, "SynthStreet"))
    return out


def test_features_are_the_scene_features_then_the_cnns_six_probabilities():
    assert ALL_FEATURES[: len(FEATURES)] == FEATURES and ALL_FEATURES[len(FEATURES)] == "has_score"
    assert ALL_FEATURES[len(FEATURES) + 1 :] == VISUAL_FEATURES and len(VISUAL_FEATURES) == 6


def test_each_regime_has_its_own_margin():
    W = np.zeros((F, 6))
    W[len(FEATURES) + 1, 0] = 1.0  # p_closer drives the first move's gain
    head = VisualDatasetHead(linear_head(W), margin=NEVER, margin_no_score=0.1)
    X = np.zeros((2, F))
    X[:, len(FEATURES) + 1] = [0.5, 0.05]
    assert head.decide(X, [None, None]) == [MOVES[0], OK]  # no detector score: margin 0.1
    assert head.decide(X, [0.9, 0.9]) == [OK, OK]  # with a score: never
    head.margin = 0.0
    assert head.decide(X, [0.9, 0.9]) == [MOVES[0], MOVES[0]]


def test_the_model_round_trips_and_a_bad_file_names_itself(tmp_path):
    W = np.arange(F * 6, dtype=float).reshape(F, 6) / 100
    model = VisualGainHeadModel(
        fusion(), "models/x.onnx", {"SynthStreet": VisualDatasetHead(linear_head(W), NEVER, 0.02)}
    )
    path = tmp_path / "v.json"
    path.write_text(json.dumps(model.to_json()))
    back = VisualGainHeadModel.load(path)
    x = np.linspace(-1, 1, F)
    assert np.allclose(back.datasets["SynthStreet"].mlp(x), model.datasets["SynthStreet"].mlp(x))
    assert back.datasets["SynthStreet"].margin == NEVER and back.datasets["SynthStreet"].margin_no_score == 0.02
    assert back.cnn == "models/x.onnx"
    raw = model.to_json()
    raw["features"] = list(FEATURES)  # a plain gain head's features
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="v.json.*visual gain-head"):
        VisualGainHeadModel.load(path)
    raw = model.to_json()
    del raw["cnn"]
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="cnn"):
        VisualGainHeadModel.load(path)
    with pytest.raises(DataError, match="train_visual_head"):
        VisualGainHeadModel.load(tmp_path / "missing.json")


def test_the_decider_reads_the_cnns_view_and_moves_only_depth(cnn_path, tmp_path):
    W = np.zeros((F, 6))
    W[len(FEATURES) + 2, 3] = -1.0  # the less the CNN says ok, the more farther-small (MOVES[3]) gains
    b = np.zeros(6)
    b[3] = 1.0
    model = VisualGainHeadModel(
        fusion(), str(cnn_path), {"SynthStreet": VisualDatasetHead(linear_head(W, b), 0.0, 0.0)}
    )
    path = tmp_path / "v.json"
    path.write_text(json.dumps(model.to_json()))
    decider = make_decider(f"vgainhead:{path}", threads=1)
    assert isinstance(decider, VisualGainHeadDecider) and decider.needs_image
    objs = street_objects(score=0.8)
    prepare_image(decider, objs)
    queries = [make_query(o, o.box) for o in objs]
    P = cnn_probs(decider.cnn, queries)  # (4, 6)
    assert P.shape == (4, 6) and np.allclose(P[:, :3].sum(1), 1) and np.allclose(P[:, 3:].sum(1), 1)
    X = decider.inputs(queries, "SynthStreet")
    assert X.shape == (4, F) and np.allclose(X[:, len(FEATURES) + 1 :], P) and np.all(X[:, len(FEATURES)] == 1)
    no_score = street_objects(score=None)
    assert np.all(decider.inputs([make_query(o, o.box) for o in no_score], "SynthStreet")[:, len(FEATURES)] == 0)
    assert decider.actions(queries) == [MOVES[3]] * 4  # gain 1 - p_ok > 0
    results = refine_objects(objs, decider, t_max=2)
    for o, r in zip(objs, results):
        np.testing.assert_array_equal(r.box.dims, o.box.dims)
        np.testing.assert_array_equal(r.box.R, o.box.R)
        assert r.box.depth > o.box.depth and r.n_calls == 2
    other = street_objects(score=None)
    for o in other:
        o.dataset = "KITTI"  # not calibrated there: never moves
    assert all(r.tokens == ["<depth_ok>"] for r in refine_objects(other, decider, t_max=2))


def test_a_plan_head_scores_the_scene_plans_beside_the_moves_inside_its_training_range():
    W = np.zeros((F, 7))  # 6 moves + 1 plan
    b = np.zeros(7)
    b[6] = 0.5  # the plan gains most wherever it is offered
    b[2] = 0.1  # else closer-large (MOVES[2])
    head = VisualDatasetHead(MLP(np.zeros(F), np.ones(F), [(W, b)]), margin=0.0, margin_no_score=0.6)
    box = Box3D([0.0, 1.0, 20.0], [1.7, 1.5, 4.1], rotation_y(0.0))
    x = np.zeros((4, F))
    x[3, 0] = 100.0  # far outside the training range: no plan, the fixed steps only
    plans = np.array([[15.0], [np.nan], [15.0], [15.0]])  # (4, 1); row 1 has none
    got = head.decide_plans(x, [0.9, 0.9, None, 0.9], [box] * 4, plans)
    assert got[0].depth == 15.0 and got[0].action.direction.name == "CLOSER"  # the token describes the move
    assert got[1].action == MOVES[2] and got[1].depth is None
    assert got[2].action == OK  # no detector score: its margin 0.6 is above every gain
    assert got[3].action == MOVES[2] and got[3].depth is None
    head.margin_no_score = 0.2
    assert head.decide_plans(x[2:3], [None], [box], plans[2:3])[0].depth == 15.0
    assert head.decide(x, [0.9] * 4) == [MOVES[2]] * 4  # no plan depths given: the moves only


def test_a_plan_model_round_trips_under_its_own_backend_name(cnn_path, tmp_path):
    W = np.zeros((F, 8))
    model = VisualGainHeadModel(
        fusion(), str(cnn_path), {"SynthStreet": VisualDatasetHead(linear_head(W, np.zeros(8)))}, plans=("fused", "row")
    )
    path = tmp_path / "p.json"
    path.write_text(json.dumps(model.to_json()))
    back = VisualGainHeadModel.load(path)
    assert back.plans == ("fused", "row")
    assert VisualGainHeadDecider(back, threads=1).name == "gain-head-visual-plans"
    assert VisualGainHeadDecider(str(path), threads=1).name == "gain-head-visual-plans"
    raw = model.to_json()
    raw["plans"] = ["fused"]  # 8 outputs but one plan
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="p.json.*6 moves"):
        VisualGainHeadModel.load(path)
    raw["plans"] = ["lidar", "row"]
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match="unknown scene plans"):
        VisualGainHeadModel.load(path)

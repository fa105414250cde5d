"""Each decision backend, the registry, and the loop's invariants under every backend."""

import numpy as np
import pytest

from refineany3d.actions import ALL_ACTIONS, Direction, target_action
from refineany3d.decision.export import onnx_bytes
from refineany3d.decision.model import Arch, DecisionCNN, save_checkpoint
from refineany3d.geometry import Box3D, Camera, projected_envelope, rotation_y
from refineany3d.refine import RefineObject, refine_objects
from refineany3d.refine.backends import (
    AlwaysOkDecider,
    BackendError,
    GeometricFitDecider,
    OnnxDecider,
    OracleDecider,
    RandomDecider,
    TorchDecider,
    fit_depth,
    make_decider,
    register_backend,
)
from refineany3d.refine.loop import make_query
from refineany3d.render import CropTransform, crop_image

K = np.array([[720.0, 0, 620], [0, 720.0, 180], [0, 0, 1]])
CAM = Camera(K, 1242, 375)


def gt_boxes():
    return [
        Box3D([2.0, 1.0, 15.0], [1.7, 1.5, 4.1], rotation_y(0.3)),
        Box3D([-4.0, 0.8, 30.0], [0.6, 1.8, 0.8], rotation_y(-1.2)),
        Box3D([0.5, 0.2, 6.0], [1.0, 0.9, 1.1], rotation_y(2.5)),
    ]


def make_obj(gt: Box3D, r: float, image=None) -> RefineObject:
    env = projected_envelope(gt, CAM)
    t = CropTransform.around_box(env)
    image = np.random.default_rng(0).integers(0, 255, (375, 1242, 3), dtype=np.uint8) if image is None else image
    return RefineObject(gt.shifted_depth(r * gt.s_obj), K, crop_image(image, t), t, env, "car", gt.depth, (1242, 375))


@pytest.fixture(scope="module")
def model_paths(tmp_path_factory) -> dict:
    """An untrained (random-init) decision model as checkpoint + ONNX: enough to test the plumbing."""
    d = tmp_path_factory.mktemp("model")
    model = DecisionCNN(Arch(64, (8, 8, 16), 32)).eval()
    save_checkpoint(model, d / "decision.pt")
    (d / "decision.onnx").write_bytes(onnx_bytes(model, 18, {"input_size": "64"}))
    return {"pt": d / "decision.pt", "dir": d, "onnx": d / "decision.onnx"}


@pytest.mark.parametrize("r", [-1.4, -0.5, -0.2, 0.0, 0.05, 0.25, 0.6, 1.3])
def test_geometric_fit_recovers_gt_depth_from_its_own_envelope(r):
    for gt in gt_boxes():
        obj = make_obj(gt, r)
        assert fit_depth(obj.box, K, projected_envelope(gt, CAM)) == pytest.approx(gt.depth, rel=2e-4)
        dec = GeometricFitDecider().decide([make_query(obj, obj.box)])[0]
        assert dec.action == target_action((obj.box.depth - gt.depth) / gt.s_obj)
        if dec.action.direction is Direction.OK:  # within the ok band: the depth is left as it is
            assert dec.depth is None
        else:
            assert dec.depth == pytest.approx(gt.depth, rel=2e-4)


def test_geometric_ok_step_leaves_the_depth():
    gt = gt_boxes()[0]
    obj = make_obj(gt, 0.05)  # 0.05 s_obj too far: inside the ok band
    res = refine_objects([obj], GeometricFitDecider(), t_max=2)[0]
    assert res.tokens == ["<depth_ok>"] and res.box.depth == obj.box.depth == res.depths[0]


def test_geometric_refiner_jumps_then_says_ok_and_needs_a_2d_box():
    obj = make_obj(gt_boxes()[0], 0.6)
    res = refine_objects([obj], GeometricFitDecider(), t_max=2)[0]
    assert res.tokens == ["<depth_closer><step_medium>", "<depth_ok>"] and res.box.depth == pytest.approx(
        15.0, rel=2e-4
    )
    obj.box2d = None
    with pytest.raises(ValueError, match="2D box"):
        GeometricFitDecider().decide([make_query(obj, obj.box)])


def test_geometric_fit_clips_the_envelope_to_the_image():
    gt = Box3D([-13.0, 1.0, 14.0], [1.7, 1.5, 4.1], rotation_y(0.3))  # sticks out of the left border
    tight = CAM.clip_box(projected_envelope(gt, CAM))
    assert tight[0] == 0.0
    assert fit_depth(gt.shifted_depth(1.5), K, tight, (1242, 375)) == pytest.approx(14.0, rel=2e-3)


def test_trivial_and_oracle_backends():
    objs = [make_obj(gt, r) for gt in gt_boxes() for r in (-0.5, 0.0, 0.9)]
    queries = [make_query(o, o.box) for o in objs]
    assert {d.action.tokens for d in AlwaysOkDecider().decide(queries)} == {"<depth_ok>"}
    a = [d.action for d in RandomDecider(7).decide(queries * 30)]
    assert a == [d.action for d in RandomDecider(7).decide(queries * 30)]
    assert a != [d.action for d in RandomDecider(8).decide(queries * 30)]
    assert set(a) == set(ALL_ACTIONS)
    res = refine_objects(objs, OracleDecider(), t_max=2)
    assert all(r.box.depth == pytest.approx(o.gt_depth) for r, o in zip(res, objs))
    with pytest.raises(ValueError, match="gt_depth"):
        OracleDecider().decide([make_query(RefineObject(objs[0].box, K, objs[0].crop, objs[0].transform), objs[0].box)])


def test_registry(model_paths):
    assert isinstance(make_decider("geometric"), GeometricFitDecider)
    assert isinstance(make_decider("always-ok"), AlwaysOkDecider)
    assert isinstance(make_decider("random", seed=3), RandomDecider)
    assert isinstance(make_decider(str(model_paths["onnx"]), threads=1), OnnxDecider)
    assert isinstance(make_decider(str(model_paths["pt"])), TorchDecider)
    assert isinstance(make_decider(str(model_paths["dir"])), TorchDecider)
    assert isinstance(make_decider(f"onnx:{model_paths['onnx']}"), OnnxDecider)
    with pytest.raises(BackendError, match="unknown decision backend 'nonsense'"):
        make_decider("nonsense")
    with pytest.raises(ValueError, match="already registered"):
        register_backend("geometric", lambda spec, **kw: AlwaysOkDecider())
    register_backend("test-ok", lambda spec, **kw: AlwaysOkDecider())
    assert isinstance(make_decider("test-ok"), AlwaysOkDecider)


BACKENDS = ["always-ok", "random", "geometric", "oracle", "onnx", "torch"]


@pytest.mark.parametrize("name", BACKENDS)
def test_loop_invariants_under_every_backend(name, model_paths):
    spec = {"onnx": str(model_paths["onnx"]), "torch": str(model_paths["dir"])}.get(name, name)
    decider = make_decider(spec, threads=1, seed=1)
    objs = [make_obj(gt, r) for gt in gt_boxes() for r in (-1.2, -0.4, -0.15, 0.0, 0.05, 0.2, 0.5, 1.0)]
    results = refine_objects(objs, decider, t_max=2)
    for o, res in zip(objs, results):
        np.testing.assert_array_equal(res.box.dims, o.box.dims)
        np.testing.assert_array_equal(res.box.R, o.box.R)
        np.testing.assert_allclose(res.box.center / res.box.depth, o.box.center / o.box.depth, atol=1e-12)
        assert 1 <= res.n_calls <= 2 and len(res.depths) == res.n_calls + 1 and res.depths[0] == o.box.depth
        assert all(t in {a.tokens for a in ALL_ACTIONS} for t in res.tokens)
        ok_at = [i for i, t in enumerate(res.tokens) if t == "<depth_ok>"]
        assert ok_at in ([], [res.n_calls - 1])  # ok ends the trace
        assert (res.exit_step == res.n_calls) == bool(ok_at)
        if name != "geometric":  # the geometric refiner jumps to its own depth; the rest move by the action
            for t, (d0, d1) in zip(res.tokens, zip(res.depths, res.depths[1:])):
                a = next(a for a in ALL_ACTIONS if a.tokens == t)
                if name != "oracle":
                    assert d1 == pytest.approx(d0 + a.depth_delta(o.box.s_obj))
                if a.direction is Direction.OK and name != "oracle":
                    assert d1 == d0


def test_fit_iou_is_the_geometry_iou():
    from refineany3d.geometry import iou_2d
    from refineany3d.refine.backends.geometric import envelopes_at, iou_at

    gt = gt_boxes()[0]
    depths = gt.depth * np.geomspace(0.3, 3.0, 50)
    target = projected_envelope(gt, CAM) + [3.0, -2.0, 1.0, 4.0]
    env = envelopes_at(gt, K, depths, None)
    np.testing.assert_allclose(iou_at(gt, K, target, depths, None), iou_2d(env, target[None])[:, 0], atol=1e-12)


def test_gated_spec_is_registered_and_needs_its_calibration(tmp_path):
    from refineany3d.errors import DataError
    from refineany3d.refine.backends import BACKENDS

    assert "gated" in BACKENDS
    with pytest.raises(DataError, match="calibrate_gate"):
        make_decider(f"gated:{tmp_path / 'm.onnx'}")

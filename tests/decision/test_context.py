"""The camera-aware decision CNN (issue 12, item 5): its context, module, training, export, backend."""

import numpy as np
import pytest
import torch

from refineany3d.config import DecisionConfig
from refineany3d.decision.context import CONTEXT_FEATURES, context_matrix, context_vector, mirror_context
from refineany3d.decision.export import onnx_bytes
from refineany3d.decision.model import Arch, DecisionCNN, count_macs, load_model, save_checkpoint
from refineany3d.errors import DataError
from refineany3d.geometry import Box3D, Camera, projected_envelope, rotation_y
from refineany3d.refine.backends import OnnxDecider, TorchDecider
from refineany3d.refine.base import Query
from refineany3d.render import CropTransform

K = np.array([[720.0, 0, 620], [0, 720.0, 180], [0, 0, 1]])
BOX = Box3D([3.0, 1.0, 15.0], [1.7, 1.5, 4.1], rotation_y(0.3))


def crop_around(box: Box3D, K: np.ndarray, w: int = 1242, h: int = 375) -> CropTransform:
    return CropTransform.around_box(projected_envelope(box, Camera(K, w, h)))


def test_context_is_f_normalised_a_zoomed_camera_reads_the_same():
    base = context_vector(K, crop_around(BOX, K), BOX)
    for s in (0.5, 0.75, 1.5):  # the Novel Camera split: K_s = diag(s, s, 1) K
        Ks = np.diag([s, s, 1.0]) @ K
        np.testing.assert_allclose(context_vector(Ks, crop_around(BOX, Ks), BOX), base, rtol=1e-6, atol=1e-9)


def test_context_reads_the_ray_the_angular_size_and_the_depth_over_size():
    c = context_vector(K, crop_around(BOX, K), BOX)
    assert c.dtype == np.float32 and c.shape == (len(CONTEXT_FEATURES),)
    assert c[0] == pytest.approx(3.0 / 15.0, abs=0.03) and c[1] == pytest.approx(1.0 / 15.0, abs=0.03)
    assert c[4] == pytest.approx(np.log(c[2]), rel=1e-5)  # fx = fy: the mean half-span is the span
    assert c[5] == pytest.approx(np.log(15.0 / BOX.s_obj), rel=1e-6)
    far = BOX.with_depth(30.0)
    c_far = context_vector(K, crop_around(far, K), far)
    assert c_far[2] < 0.6 * c[2] and c_far[5] == pytest.approx(np.log(30.0 / BOX.s_obj), rel=1e-6)


def test_mirror_flips_only_the_ray_x_like_a_mirrored_scene():
    t = crop_around(BOX, K)
    c = context_vector(K, t, BOX)
    w = 2 * K[0, 2]  # a camera whose principal point is the image centre: the mirror maps u -> w - u
    mirrored_t = CropTransform(w - t.x0 - t.size / t.scale, t.y0, t.scale, t.size)
    np.testing.assert_allclose(mirror_context(c), context_vector(K, mirrored_t, BOX), rtol=1e-6, atol=1e-9)
    assert context_matrix([], [], []).shape == (0, len(CONTEXT_FEATURES))


def test_camera_aware_module_draws_ray_channels_and_needs_its_context():
    arch = Arch(64, (8, 8, 16), 32, context=len(CONTEXT_FEATURES))
    assert arch.in_channels == 7 and Arch.from_dict(arch.to_dict()) == arch
    assert count_macs(arch) > count_macs(Arch(64, (8, 8, 16), 32))
    model = DecisionCNN(arch).eval()
    x, ctx = torch.rand(3, 3, 64, 64), torch.from_numpy(np.stack([context_vector(K, crop_around(BOX, K), BOX)] * 3))
    d, m = model(x, ctx)
    assert d.shape == (3, 3) and m.shape == (3, 3)
    other = ctx.clone()
    other[:, 0] += 0.5  # another ray: the same picture must read differently
    assert not torch.allclose(model(x, other)[0], d)
    with pytest.raises(ValueError, match="context input"):
        model(x)
    assert Arch.from_dict({"input_size": 64, "width": [8, 8, 16], "hidden": 32}).context == 0  # old checkpoints


@pytest.fixture(scope="module")
def camaware_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("camaware")
    torch.manual_seed(0)
    model = DecisionCNN(Arch(64, (8, 8, 16), 32, context=len(CONTEXT_FEATURES))).eval()
    save_checkpoint(model, d / "decision.pt", {"context": list(CONTEXT_FEATURES)})
    meta = {"input_size": "64", "context": '["' + '", "'.join(CONTEXT_FEATURES) + '"]'}
    (d / "decision.onnx").write_bytes(onnx_bytes(model, 18, meta))
    return model, d


def queries(n: int = 5) -> list[Query]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        box = BOX.with_depth(8.0 + 4 * i)
        t = crop_around(box, K)
        out.append(Query(rng.integers(0, 255, (336, 336, 3), dtype=np.uint8), box, K, t))
    return out


def test_onnx_and_torch_backends_feed_the_same_context(camaware_model):
    model, d = camaware_model
    onnx_dec, torch_dec = OnnxDecider(d / "decision.onnx", batch_size=2), TorchDecider(d, batch_size=2)
    assert onnx_dec.name == "decision-cnn-onnx-camaware" and torch_dec.name == "decision-cnn-torch-camaware"
    qs = queries()
    from refineany3d.decision.codec import preprocess

    x = preprocess([q.image for q in qs], 64)
    ref = model(torch.from_numpy(x), torch.from_numpy(onnx_dec.contexts(qs)))[0].detach().numpy()
    np.testing.assert_allclose(onnx_dec.logits(x, onnx_dec.contexts(qs))[0], ref, atol=1e-4)
    assert [a.action for a in onnx_dec.decide(qs)] == [a.action for a in torch_dec.decide(qs)]


def test_a_model_reading_another_context_is_refused(tmp_path):
    model = DecisionCNN(Arch(64, (8, 8, 16), 32, context=len(CONTEXT_FEATURES))).eval()
    save_checkpoint(model, tmp_path / "decision.pt", {"context": ["ray_x", "focal_px", "a", "b", "c", "d"]})
    with pytest.raises(DataError, match="reads context"):
        TorchDecider(tmp_path)


def test_stage_trains_exports_and_compares_the_camera_aware_twin(kitti_samples, tmp_path):
    import json
    from dataclasses import replace

    from refineany3d.config import Params
    from refineany3d.experiments.camaware import train_camaware

    params = Params()
    params.decision = DecisionConfig(input_size=64, epochs=1, batch_size=32, workers=0, calibrate=False)
    params.export = replace(params.export, parity_samples=4, eval_samples=8, int8=False)
    twin = tmp_path / "twin_run.json"
    twin.write_text(json.dumps({"best": {"epoch": 3, "DirAcc": 50.0, "FullAcc": 30.0}}))
    rec = train_camaware(
        params,
        kitti_samples["samples"],
        kitti_samples["crops"],
        tmp_path / "m",
        tmp_path / "m.onnx",
        tmp_path / "camaware.json",
        twin,
        progress=False,
    )
    assert rec["context"] == list(CONTEXT_FEATURES) and rec["epochs"] == 1
    assert rec["export"]["parity"]["passed"]
    assert json.loads((tmp_path / "camaware.json").read_text())["train"]["best"] == rec["train"]["best"]
    assert rec["val_change"]["DirAcc"] == round(rec["train"]["best"]["DirAcc"] - 50.0, 2)
    model, ckpt = load_model(tmp_path / "m")
    assert ckpt["context"] == list(CONTEXT_FEATURES) and model.arch.context == len(CONTEXT_FEATURES)
    assert float(model.context[0].running_var.sum()) != float(len(CONTEXT_FEATURES))  # batch norm saw contexts
    dec = OnnxDecider(tmp_path / "m.onnx")
    assert dec.name == "decision-cnn-onnx-camaware" and dec.context == CONTEXT_FEATURES
    assert len(dec.decide(queries(3))) == 3

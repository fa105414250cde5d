"""ONNX export: dynamic batch axis, parity with torch inside the stage (<= 1e-4 or it fails),
int8 copy with its accuracy change, and the onnx backend deciding as the torch backend does."""

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

import refineany3d.decision.export as export_mod
from refineany3d.config import ExportConfig
from refineany3d.decision.export import ParityError, export_decision
from refineany3d.decision.model import load_model
from refineany3d.refine.backends import OnnxDecider, TorchDecider, make_decider
from refineany3d.refine.base import Query


@pytest.fixture(scope="module")
def exported(trained_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    cfg = ExportConfig(parity_samples=16, eval_samples=60)
    report = export_decision(
        cfg,
        trained_model["dir"],
        trained_model["samples"],
        out / "decision.onnx",
        out / "decision.int8.onnx",
        out / "export.json",
        trained_model["crops"],
    )
    return {"out": out, "report": report, **trained_model}


def test_parity_and_metrics_file(exported):
    r = json.loads((exported["out"] / "export.json").read_text())
    assert r["parity"]["passed"] and r["parity"]["max_abs_diff"] <= 1e-4 and set(r["parity"]["by_batch"]) == {"1", "16"}
    assert r["dynamic_batch"] and "stand-in" in r["note"]
    q = r["int8"]
    assert (
        q["DirAcc_change"] == pytest.approx(q["DirAcc"] - r["float"]["DirAcc"], abs=0.01) and q["n"] == r["float"]["n"]
    )
    assert (exported["out"] / "decision.int8.onnx").stat().st_size < (exported["out"] / "decision.onnx").stat().st_size


def test_dynamic_batch_axis_matches_torch(exported):
    model, _ = load_model(exported["dir"])
    sess = ort.InferenceSession(str(exported["out"] / "decision.onnx"), providers=["CPUExecutionProvider"])
    for b in (1, 3, 7):
        x = np.random.default_rng(b).random((b, 3, 64, 64), dtype=np.float32)
        d, m = sess.run(None, {"image": x})
        with torch.no_grad():
            dt, mt = model(torch.from_numpy(x))
        assert d.shape == (b, 3) and np.abs(d - dt.numpy()).max() < 1e-4 and np.abs(m - mt.numpy()).max() < 1e-4


def test_onnx_backend_decides_like_torch(exported):
    rng = np.random.default_rng(0)
    queries = [Query(rng.integers(0, 256, (336, 336, 3), dtype=np.uint8), None, None, None) for _ in range(40)]
    onnx = make_decider(str(exported["out"] / "decision.onnx"), threads=1)
    torch_dec = make_decider(str(exported["dir"]))
    assert isinstance(onnx, OnnxDecider) and isinstance(torch_dec, TorchDecider)
    assert onnx.name == "decision-cnn-onnx" and OnnxDecider(exported["out"] / "decision.int8.onnx").name.endswith(
        "int8"
    )
    assert [d.action for d in onnx.decide(queries)] == [d.action for d in torch_dec.decide(queries)]


def test_stage_fails_beyond_the_tolerance_and_writes_no_model(exported, monkeypatch, tmp_path):
    real = export_mod.onnx_bytes

    def drifted(model, opset, meta):  # an exporter that got one bias wrong
        bad, _ = load_model(exported["dir"])
        with torch.no_grad():
            bad.direction.bias += 0.01
        return real(bad, opset, meta)

    monkeypatch.setattr(export_mod, "onnx_bytes", drifted)
    with pytest.raises(ParityError, match="not written"):
        export_decision(
            ExportConfig(parity_samples=4, eval_samples=4, int8=False),
            exported["dir"],
            exported["samples"],
            tmp_path / "m.onnx",
            None,
            tmp_path / "export.json",
            exported["crops"],
        )
    assert not (tmp_path / "m.onnx").exists()
    assert json.loads((tmp_path / "export.json").read_text())["parity"]["passed"] is False


def test_the_training_crop_travels_with_the_model_to_inference(exported, tmp_path):
    """The crop spec of the training samples is recorded in run.json and the checkpoint, carried
    into the ONNX metadata, and read by both deciders; inference cuts its crops with it."""
    from refineany3d.decision.model import save_checkpoint
    from refineany3d.geometry import Camera
    from refineany3d.refine.predictions import objects_of_image
    from refineany3d.render import PAPER_CROP, CropSpec, crop_of

    assert exported["run"]["crop"] == PAPER_CROP.to_dict()
    model, ckpt = load_model(exported["dir"])
    assert CropSpec.from_dict(ckpt["crop"]) == PAPER_CROP == crop_of(make_decider(str(exported["dir"])))
    other = CropSpec(224, 2.0)  # as if perturb.crop_size / crop_margin had been changed
    save_checkpoint(
        model,
        tmp_path / "m" / "decision.pt",
        {k: v for k, v in ckpt.items() if k not in ("format", "arch", "state_dict")} | {"crop": other.to_dict()},
    )
    export_decision(
        ExportConfig(parity_samples=4, eval_samples=0),
        tmp_path / "m",
        exported["samples"],
        tmp_path / "m.onnx",
        None,
        tmp_path / "export.json",
        exported["crops"],
    )
    for dec in (make_decider(str(tmp_path / "m")), make_decider(str(tmp_path / "m.onnx"))):
        assert crop_of(dec) == other
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pred = {
        "center_cam": [0.0, 0.0, 10.0],
        "dimensions": [1.0, 1.0, 1.0],
        "pose": np.eye(3).tolist(),
        "score": 0.9,
        "bbox": [300.0, 220.0, 40.0, 40.0],
        "category_name": "car",
    }
    (obj,) = objects_of_image({"id": 1}, None, Camera(K, 640, 480), [(0, pred)], ["p[0]"], "f.json", "", other)
    assert obj.transform.size == 224 and obj.transform.scale == pytest.approx(224 / (2.0 * 40))

"""Export the decision model to ONNX (stage `export`), parity-checked against torch.

    python -m stages.export --params params.yaml --model models/decision --samples data/samples.parquet \
        --out models/decision.onnx --int8-out models/decision.int8.onnx --metrics metrics/export.json

The graph takes float32 RGB in [0, 1], (batch, 3, S, S), with a DYNAMIC batch axis, and returns
the direction and magnitude logits (batch, 3) each; input size, checkpoint format, git SHA and
the stand-in note ride along as ONNX metadata. Parity: the model's own validation samples
(rendered with the shared render function, no augmentation) go through torch and onnxruntime in
two batch sizes; if the max |logit difference| exceeds `export.parity_atol` (1e-4) the stage
FAILS and the ONNX file is not written. Optionally an int8 copy (onnxruntime dynamic
quantisation: int8 weights, activations quantised per batch at run time) is written and its
DirAcc / FullAcc on `eval_samples` validation samples compared with the float model's.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ..config import ExportConfig
from ..errors import RefineAny3DError
from ..io.atomic import atomic_write_bytes, atomic_write_json
from .codec import CONTEXT_NAME, INPUT_NAME, feeds
from .data import read_samples, render_row, row_context, split_by_annotation
from .model import CHECKPOINT_FORMAT, STAND_IN_NOTE, DecisionCNN, decode, load_model, preprocess
from .scene import reads_scene

OUTPUT_NAMES = ["direction_logits", "magnitude_logits"]


class ParityError(RefineAny3DError):
    """onnxruntime's logits differ from torch's by more than the tolerance."""


def onnx_bytes(model: DecisionCNN, opset: int, metadata: dict[str, str]) -> bytes:
    """The serialised ONNX graph of the model (dynamic batch axis) with metadata props; a
    camera-aware model takes (image, context)."""
    import onnx

    s, c = model.arch.input_size, model.arch.context
    batch = torch.export.Dim("batch", min=1, max=65536)
    args, names, shapes = (torch.zeros(2, 3, s, s),), [INPUT_NAME], {"x": {0: batch}}
    if c:
        args, names, shapes = (*args, torch.zeros(2, c)), [*names, CONTEXT_NAME], {**shapes, "ctx": {0: batch}}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.onnx"
        torch.onnx.export(
            model.eval(),
            args,
            str(path),
            input_names=names,
            output_names=OUTPUT_NAMES,
            opset_version=opset,
            dynamo=True,
            verbose=False,
            dynamic_shapes=shapes,
        )
        proto = onnx.load(str(path))
    onnx.helper.set_model_props(proto, metadata)
    onnx.checker.check_model(proto)
    return proto.SerializeToString()


def validation_images(
    checkpoint: dict, samples: Path, crops_root: Path | None, n: int
) -> tuple[np.ndarray, np.ndarray | None, list]:
    """Up to n rendered validation samples (B, 3, S, S) of the checkpoint's own split, their
    contexts (B, C) (None for an image-only model), and targets."""
    from .train import table_actions

    split = checkpoint["split"]
    table = read_samples(samples, crops_root, split["splits"])
    _, va = split_by_annotation(table.ann_id, split["val_fraction"], split["seed"])
    if n:
        va = va[np.linspace(0, len(va) - 1, min(n, len(va))).astype(int)] if len(va) > n else va
    sub = table.subset(va)
    imgs = [render_row(sub, i, None, None) for i in range(len(sub))]
    names = checkpoint.get("context") or []
    ctx = np.stack([row_context(sub, i, scene=reads_scene(names)) for i in range(len(sub))]) if names else None
    return preprocess(imgs, int(checkpoint["arch"]["input_size"])), ctx, table_actions(sub)


def session(model_bytes: bytes, threads: int):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
    return ort.InferenceSession(model_bytes, opts, providers=["CPUExecutionProvider"])


def run_session(sess, x: np.ndarray, batch: int, ctx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    outs = [
        sess.run(None, feeds(x[i : i + batch], None if ctx is None else ctx[i : i + batch]))
        for i in range(0, len(x), batch)
    ]
    return np.concatenate([o[0] for o in outs]), np.concatenate([o[1] for o in outs])


def parity(model: DecisionCNN, sess, x: np.ndarray, ctx: np.ndarray | None = None) -> dict:
    """Max |torch - onnxruntime| over both heads, with batch 1 and batch len(x)."""
    with torch.inference_mode():
        ref = [t.numpy() for t in model(torch.from_numpy(x), None if ctx is None else torch.from_numpy(ctx))]
    diffs = {}
    for batch in (1, len(x)):
        got = run_session(sess, x, batch, ctx)
        diffs[batch] = float(max(np.abs(got[k] - ref[k]).max() for k in range(2)))
    return {"max_abs_diff": max(diffs.values()), "by_batch": {str(b): d for b, d in diffs.items()}, "samples": len(x)}


def accuracy(sess, x: np.ndarray, targets: list, batch: int = 64, ctx: np.ndarray | None = None) -> dict:
    from ..eval.decisions import first_step_metrics

    t0 = time.perf_counter()
    d, m = run_session(sess, x, batch, ctx)
    ms = 1000 * (time.perf_counter() - t0) / max(len(x), 1)
    r = first_step_metrics(decode(d, m), targets)
    return {"DirAcc": r["DirAcc"], "FullAcc": r["FullAcc"], "n": r["n"], "ms_per_sample": round(ms, 3)}


def quantize_int8(model_bytes: bytes, metadata: dict[str, str]) -> bytes:
    """onnxruntime dynamic quantisation (QInt8 weights) of the float graph."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "f.onnx", Path(tmp) / "q.onnx"
        src.write_bytes(model_bytes)
        quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8)
        proto = onnx.load(str(dst))
    onnx.helper.set_model_props(proto, {**metadata, "quantization": "int8-dynamic"})
    return proto.SerializeToString()


def export_decision(
    cfg: ExportConfig,
    model_path: str | Path,
    samples: str | Path,
    out: str | Path,
    int8_out: str | Path | None,
    metrics_out: str | Path,
    crops_root: str | Path | None = None,
) -> dict:
    """Export, check parity (raise ParityError beyond cfg.parity_atol), optionally quantise; write metrics."""
    from ..provenance import git_revision

    model, ckpt = load_model(model_path)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "input_size": str(model.arch.input_size),
        "note": STAND_IN_NOTE,
        "git_sha": git_revision()["sha"],
        "inputs": "float32 RGB in [0, 1], (batch, 3, S, S)",
    }
    if model.arch.context:
        meta["inputs"] += f"; context float32 (batch, {model.arch.context})"
        meta["context"] = json.dumps(ckpt.get("context") or [])
    if ckpt.get("scene_calibration"):  # a scene-aware model reads its opinions under this fusion calibration
        meta["scene_calibration"] = json.dumps(ckpt["scene_calibration"])
    if ckpt.get("crop"):  # the crops it was trained on (absent in checkpoints from before they were recorded)
        meta["crop"] = json.dumps(ckpt["crop"])
    blob = onnx_bytes(model, cfg.opset, meta)
    sess = session(blob, cfg.threads)
    n = max(cfg.parity_samples, cfg.eval_samples) if cfg.eval_samples else 0
    x, ctx, targets = validation_images(ckpt, Path(samples), Path(crops_root) if crops_root else None, n)
    head = None if ctx is None else ctx[: cfg.parity_samples]
    par = {**parity(model, sess, x[: cfg.parity_samples], head), "atol": cfg.parity_atol}
    par["passed"] = par["max_abs_diff"] <= cfg.parity_atol
    report = {
        "model": "decision-cnn",
        "note": STAND_IN_NOTE,
        "checkpoint": str(model_path),
        "onnx": str(out),
        "opset": cfg.opset,
        "dynamic_batch": True,
        "input_size": model.arch.input_size,
        "parity": par,
    }
    if not par["passed"]:
        atomic_write_json(metrics_out, report, indent=2)
        raise ParityError(
            f"export: max |logit(torch) - logit(onnx)| = {par['max_abs_diff']:.3g} > {cfg.parity_atol}; "
            f"{out} not written"
        )
    atomic_write_bytes(out, blob)
    report["float"] = accuracy(sess, x, targets, ctx=ctx)
    if cfg.int8 and int8_out:
        q = quantize_int8(blob, meta)
        atomic_write_bytes(int8_out, q)
        acc = accuracy(session(q, cfg.threads), x, targets, ctx=ctx)
        report["int8"] = {
            "path": str(int8_out),
            **acc,
            "DirAcc_change": round(acc["DirAcc"] - report["float"]["DirAcc"], 2),
            "FullAcc_change": round(acc["FullAcc"] - report["float"]["FullAcc"], 2),
            "bytes": len(q),
            "float_bytes": len(blob),
        }
    atomic_write_json(metrics_out, report, indent=2)
    return report


__all__ = ["ParityError", "export_decision", "onnx_bytes", "parity", "quantize_int8"]

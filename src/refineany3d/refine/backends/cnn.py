"""The small CNN decision model as a backend: onnxruntime (the deployment path) or torch.

Both are the CPU STAND-IN for the VLM (refineany3d.decision.model): they read only the rendered
image of each query, downscale it to the model's input size, and decode the two heads into an
action (argmax direction; argmax magnitude unless ok). `decide` runs the queries in batches of
`batch_size`; `logits(x)` exposes the raw heads for the export parity check.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...errors import DataError
from ...render import CropSpec
from ..base import Decision, Query

DEFAULT_BATCH = 64


class _CNNDecider:
    input_size: int
    batch_size: int

    def logits(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        from ...decision.codec import decode, preprocess  # torch-free: the ONNX path never imports torch

        actions = []
        for i in range(0, len(queries), self.batch_size):
            x = preprocess([q.image for q in queries[i : i + self.batch_size]], self.input_size)  # (B, 3, S, S)
            actions += decode(*self.logits(x))
        return [Decision(a) for a in actions]


class OnnxDecider(_CNNDecider):
    """The exported decision model under onnxruntime (CPU), `threads` intra-op threads."""

    def __init__(self, path: str | Path, threads: int = 2, batch_size: int = DEFAULT_BATCH):
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(self.path, None, "ONNX decision model not found (run the export stage)")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
            meta = self.session.get_modelmeta().custom_metadata_map
            shape = self.session.get_inputs()[0].shape  # ['batch', 3, S, S]
            self.input_size = int(meta.get("input_size", shape[-1]))
            self.crop = CropSpec.from_dict(json.loads(meta["crop"]) if "crop" in meta else None)
        except Exception as e:  # noqa: BLE001 - onnxruntime's InvalidProtobuf / Fail / ... share no base class
            first = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
            raise DataError(
                self.path, None, f"not a loadable ONNX decision model (truncated or not ONNX?): {first}"
            ) from None
        self.input_name = self.session.get_inputs()[0].name
        self.batch_size = batch_size
        self.name = "decision-cnn-onnx-int8" if meta.get("quantization") == "int8-dynamic" else "decision-cnn-onnx"

    def logits(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, m = self.session.run(None, {self.input_name: np.ascontiguousarray(x, dtype=np.float32)})
        return d, m


class TorchDecider(_CNNDecider):
    """The trained checkpoint (decision.pt, or its run folder) under torch, `threads` threads."""

    name = "decision-cnn-torch"

    def __init__(self, path: str | Path, threads: int = 2, batch_size: int = DEFAULT_BATCH):
        import torch

        from ...decision.model import load_model

        torch.set_num_threads(threads)
        self.model, self.checkpoint = load_model(path)
        self.input_size = self.model.arch.input_size
        self.crop = CropSpec.from_dict(self.checkpoint.get("crop"))
        self.batch_size = batch_size

    def logits(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import torch

        with torch.inference_mode():
            d, m = self.model(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)))
        return d.numpy(), m.numpy()

"""The small CNN decision model as a backend: onnxruntime (the deployment path) or torch.

Both are the CPU STAND-IN for the VLM (refineany3d.decision.model): they read only the rendered
image of each query, downscale it to the model's input size, and decode the two heads into an
action (argmax direction; argmax magnitude unless ok). `decide` runs the queries in batches of
`batch_size`; `logits(x)` exposes the raw heads for the export parity check. A camera-aware model
(decision.context, issue 12 item 5) also gets each query's context from its K, crop transform and
box (refineany3d.decision.context); its backend name ends in `-camaware`. A scene-aware model
(decision.scene, issue 12 item 4) carries the scene-fusion calibration it was trained with: its
`prepare_image` fits each image's ground plane from the detector's boxes (leave-one-out) and its
context gains the scene opinions relative to the judged box (refineany3d.decision.scene); its name
ends in `-scene`. Objects without a score, 2D box or calibrated dataset read "no scene" (zeros).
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
    context: tuple[str, ...] = ()  # the camera-aware context features the model reads; () = image only
    threads: int = 1  # CPU threads for the model and the batch's downscale
    fusion = None  # a scene-aware model's FusionModel (refine.fusion); None = no scene inputs

    def logits(self, x: np.ndarray, ctx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        from ...decision.codec import decode  # torch-free: the ONNX path never imports torch

        actions = []
        for i in range(0, len(queries), self.batch_size):
            actions += decode(*self.logits(*self.inputs(queries[i : i + self.batch_size])))
        return [Decision(a) for a in actions]

    def inputs(self, queries: Sequence[Query]) -> tuple[np.ndarray, np.ndarray | None]:
        """The model's two inputs for a batch: images (B, 3, S, S) and contexts (B, C) or None."""
        from ...decision.codec import preprocess

        return preprocess([q.image for q in queries], self.input_size, self.threads), self.contexts(queries)

    def contexts(self, queries: Sequence[Query]) -> np.ndarray | None:
        """(B, C) the queries' camera-aware contexts, None for an image-only model."""
        if not self.context:
            return None
        from ...decision.context import context_matrix

        ctx = context_matrix([q.K for q in queries], [q.transform for q in queries], [q.box for q in queries])
        if self.fusion is None:
            return ctx
        from ...decision.scene import scene_matrix

        raws = [getattr(q.scene, "raw", None) for q in queries]
        return np.concatenate([ctx, scene_matrix(raws, [q.box.depth for q in queries])], axis=1)  # (B, C + F)

    def prepare_image(self, objects: Sequence) -> None:
        """A scene-aware model: set each object's SceneInput from ONE image's detector boxes (all of
        one sub-dataset); objects without a score or 2D box get none. An image-only model: nothing."""
        if self.fusion is None:
            return
        from ...decision.scene import SceneInput

        for o in objects:
            o.scene = None
        for o, raw in object_scenes(self.fusion.for_dataset(objects[0].dataset), objects):
            o.scene = SceneInput(raw)


def object_scenes(cal, objects: Sequence) -> list[tuple[object, np.ndarray]]:
    """(object, raw scene vector; decision.scene.raw_scene) of the objects of ONE image, all of one
    sub-dataset, that join the plane fit (fusion.object_hints), under `cal` (a DatasetFusion; None: [])."""
    from ...decision.scene import raw_scene
    from ..fusion import object_hints

    return [(o, raw_scene(cal, o.box, float(o.score), h, o.category)) for o, h in object_hints(cal, objects)]


def check_context(path: Path, names: list[str]) -> tuple[str, ...]:
    """The model's recorded context features, which must be ones this code computes: the camera's,
    optionally followed by the scene's."""
    from ...decision.context import CONTEXT_FEATURES
    from ...decision.scene import SCENE_FEATURES

    known = (list(CONTEXT_FEATURES), list(CONTEXT_FEATURES) + list(SCENE_FEATURES))
    if names and list(names) not in known:
        raise DataError(path, None, f"decision model reads context {names}, this version computes {known[-1]}")
    return tuple(names)


def scene_fusion(path: Path, names: tuple[str, ...], raw: dict | None):
    """A scene-aware model's FusionModel (from the calibration stored with it), None for the others;
    a DataError when the model reads scene features but carries no calibration."""
    from ...decision.scene import reads_scene
    from ..fusion import FusionModel

    if not reads_scene(names):
        return None
    if not raw:
        raise DataError(path, None, "scene-aware decision model without its scene_calibration")
    return FusionModel.from_json(raw, path)


def backend_suffix(decider: _CNNDecider) -> str:
    return ("-camaware" if decider.context else "") + ("-scene" if decider.fusion is not None else "")


class OnnxDecider(_CNNDecider):
    """The exported decision model under onnxruntime (CPU), `threads` intra-op threads."""

    def __init__(self, path: str | Path, threads: int = 2, batch_size: int = DEFAULT_BATCH):
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(self.path, None, "ONNX decision model not found (run the export stage)")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
        # no busy-waiting between runs: the loop renders and downscales (on the same cores) between
        # two calls, and spinning threads slowed each call by ~20 % (benchmarks/refine.py)
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
            meta = self.session.get_modelmeta().custom_metadata_map
            shape = self.session.get_inputs()[0].shape  # ['batch', 3, S, S]
            self.input_size = int(meta.get("input_size", shape[-1]))
            self.crop = CropSpec.from_dict(json.loads(meta["crop"]) if "crop" in meta else None)
            names = json.loads(meta.get("context", "[]"))
        except Exception as e:  # noqa: BLE001 - onnxruntime's InvalidProtobuf / Fail / ... share no base class
            first = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
            raise DataError(
                self.path, None, f"not a loadable ONNX decision model (truncated or not ONNX?): {first}"
            ) from None
        self.context = check_context(self.path, names)
        self.fusion = scene_fusion(self.path, self.context, json.loads(meta.get("scene_calibration", "null")))
        self.input_names = tuple(i.name for i in self.session.get_inputs())  # (image[, context])
        self.batch_size, self.threads = batch_size, threads
        self.name = "decision-cnn-onnx-int8" if meta.get("quantization") == "int8-dynamic" else "decision-cnn-onnx"
        self.name += backend_suffix(self)

    def logits(self, x: np.ndarray, ctx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        from ...decision.codec import feeds

        d, m = self.session.run(None, feeds(x, ctx, self.input_names))
        return d, m


class TorchDecider(_CNNDecider):
    """The trained checkpoint (decision.pt, or its run folder) under torch, `threads` threads."""

    def __init__(self, path: str | Path, threads: int = 2, batch_size: int = DEFAULT_BATCH):
        import torch

        from ...decision.model import load_model

        torch.set_num_threads(threads)
        self.model, self.checkpoint = load_model(path)
        self.input_size = self.model.arch.input_size
        self.crop = CropSpec.from_dict(self.checkpoint.get("crop"))
        self.context = check_context(Path(path), self.checkpoint.get("context") or [])
        self.fusion = scene_fusion(Path(path), self.context, self.checkpoint.get("scene_calibration"))
        self.batch_size, self.threads = batch_size, threads
        self.name = "decision-cnn-torch" + backend_suffix(self)

    def logits(self, x: np.ndarray, ctx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        import torch

        c = None if ctx is None else torch.from_numpy(np.ascontiguousarray(ctx, dtype=np.float32))
        with torch.inference_mode():
            d, m = self.model(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)), c)
        return d.numpy(), m.numpy()

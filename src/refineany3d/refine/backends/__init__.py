"""Decision backends behind the one `Decider` interface, and the registry that builds them.

    make_decider("models/decision.onnx")        onnxruntime, the CNN stand-in for the VLM
    make_decider("models/decision")             torch, the same model's checkpoint (folder or .pt)
    make_decider("geometric")                   geometric projection fitting (paper App. A.1)
    make_decider("always-ok") / ("random")      trivial baselines (random is seeded)
    make_decider("oracle")                      reads the GT depth: tests / sanity checks only

A spec is a backend name or a model path. Other backends (the VLM ones) join with
`register_backend(name, factory)`, where factory(spec, threads=..., seed=...) -> Decider; a
name may be followed by ':' and an argument that its factory parses (e.g. "vlm:PATH").
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from ...errors import RefineAny3DError
from ..base import Decider
from .cnn import OnnxDecider, TorchDecider
from .geometric import GeometricFitDecider, fit_depth
from .oracle import OracleDecider
from .trivial import AlwaysOkDecider, RandomDecider

Factory = Callable[..., Decider]


class BackendError(RefineAny3DError, ValueError):
    """An unknown backend spec."""


BACKENDS: dict[str, Factory] = {
    "geometric": lambda spec, **kw: GeometricFitDecider(),
    "always-ok": lambda spec, **kw: AlwaysOkDecider(),
    "random": lambda spec, seed=0, **kw: RandomDecider(seed),
    "oracle": lambda spec, **kw: OracleDecider(),
    "onnx": lambda spec, threads=2, **kw: OnnxDecider(spec.split(":", 1)[1], threads),
    "torch": lambda spec, threads=2, **kw: TorchDecider(spec.split(":", 1)[1], threads),
}


def register_backend(name: str, factory: Factory) -> None:
    """Add a backend (e.g. the VLM's) under a name the CLI and stages accept."""
    if name in BACKENDS:
        raise ValueError(f"backend {name!r} is already registered")
    BACKENDS[name] = factory


def has_prefix(spec: str) -> bool:
    """'name:arg' (e.g. 'vlm-nocot:models/refiner', 'gated:models/decision.onnx'), not a plain path."""
    return ":" in spec and not Path(spec).exists()


def spec_model_path(spec: str) -> Path:
    """The model file or folder a spec names: 'vlm-nocot:models/refiner' -> models/refiner."""
    return Path(spec.split(":", 1)[1]) if has_prefix(spec) else Path(spec)


def make_decider(spec: str, threads: int = 2, seed: int = 0) -> Decider:
    """A backend from a name ('geometric', 'always-ok', 'random', 'oracle', 'name:arg') or a
    model path (*.onnx -> onnxruntime; *.pt or a folder with decision.pt -> torch)."""
    name = spec.split(":", 1)[0] if has_prefix(spec) else spec
    if name in BACKENDS:
        return BACKENDS[name](spec, threads=threads, seed=seed)
    path = Path(spec)
    if path.suffix == ".onnx":
        return OnnxDecider(path, threads)
    if path.suffix == ".pt" or (path / "decision.pt").is_file():
        return TorchDecider(path, threads)
    known = ", ".join(sorted(BACKENDS))
    raise BackendError(f"unknown decision backend {spec!r}: give a backend name ({known}) or a model path "
                     "(.onnx, .pt, or a folder with decision.pt)")


__all__ = ["AlwaysOkDecider", "BACKENDS", "BackendError", "GeometricFitDecider", "OnnxDecider", "OracleDecider", "RandomDecider",
           "TorchDecider", "fit_depth", "has_prefix", "make_decider", "register_backend", "spec_model_path"]


# The VLM backends of refineany3d.vlm.backend ("vlm:PATH", "vlm-nocot:PATH",
# "vllm:URL[,EXPORTED_FOLDER[,MODEL]]", "vllm-nocot:..."), imported on first use (transformers is heavy).
def _vlm_factory(spec: str, threads: int = 2, seed: int = 0, **kw) -> Decider:
    from ...vlm.backend import make_vlm_decider
    return make_vlm_decider(spec, threads=threads)


for _name in ("vlm", "vlm-nocot", "vllm", "vllm-nocot"):
    register_backend(_name, _vlm_factory)


# "gated:MODEL": a CNN decision model behind its val-calibrated abstention gate (MODEL.gate.json,
# stage calibrate_gate; refineany3d.experiments.gate), imported on first use.
def _gated_factory(spec: str, threads: int = 2, seed: int = 0, **kw) -> Decider:
    from ...experiments.gate import make_gated
    return make_gated(spec, threads=threads)


register_backend("gated", _gated_factory)


# "fusion:CALIBRATION.json": the non-visual scene-fusion backend (detector depth x ground plane,
# refineany3d.refine.fusion; stage calibrate_fusion), imported on first use.
def _fusion_factory(spec: str, threads: int = 2, seed: int = 0, **kw) -> Decider:
    from .fusion import make_fusion
    return make_fusion(spec, threads=threads)


register_backend("fusion", _fusion_factory)


# "regressor:MODEL.json": the scene regressor trained on cross-fitted detector boxes
# (refineany3d.refine.regressor; stage train_regressor), imported on first use.
def _regressor_factory(spec: str, threads: int = 2, seed: int = 0, **kw) -> Decider:
    from .fusion import make_regressor
    return make_regressor(spec, threads=threads)


register_backend("regressor", _regressor_factory)

"""Decision backends behind the one `Decider` interface (the registry: refine.backends.registry).

    make_decider("models/decision.onnx")        onnxruntime, the CNN stand-in for the VLM
    make_decider("models/decision")             torch, the same model's checkpoint (folder or .pt)
    make_decider("geometric")                   geometric projection fitting (paper App. A.1)
    make_decider("always-ok") / ("random")      trivial baselines (random is seeded)
    make_decider("oracle")                      reads the GT depth: tests / sanity checks only
    make_decider("gated:models/decision.onnx")  the CNN behind its val-calibrated gate (stage calibrate_gate)
    make_decider("fusion:models/fusion.json")   scene fusion: detector depth x ground plane (non-visual)
    make_decider("regressor:MODEL.json")        the scene regressor on cross-fitted detector boxes (non-visual)
    make_decider("gainhead:MODEL.json")         the per-action IoU-gain head (non-visual)
    make_decider("ground:FUSION.json,SPEC")     an image backend SPEC shown the ground plane (horizon + drop lines)
    make_decider("vlm:PATH") / ("vlm-nocot:PATH") / ("vllm:URL[,FOLDER[,MODEL]]") / ("vllm-nocot:...")

A spec is a backend name or a model path. Other backends join with
`register_backend(name, factory)`, where factory(spec, threads=..., seed=...) -> Decider; a
name may be followed by ':' and an argument that its factory parses (e.g. "vlm:PATH"). The heavy
ones are registered as "module:function" strings, imported on first use.
"""

from __future__ import annotations

from .cnn import OnnxDecider, TorchDecider
from .geometric import GeometricFitDecider, fit_depth
from .oracle import OracleDecider
from .registry import BACKENDS, BackendError, has_prefix, make_decider, register_backend, spec_model_path
from .trivial import AlwaysOkDecider, RandomDecider

register_backend("geometric", lambda spec, **kw: GeometricFitDecider())
register_backend("always-ok", lambda spec, **kw: AlwaysOkDecider())
register_backend("random", lambda spec, seed=0, **kw: RandomDecider(seed))
register_backend("oracle", lambda spec, **kw: OracleDecider())
register_backend("onnx", lambda spec, threads=2, **kw: OnnxDecider(spec.split(":", 1)[1], threads))
register_backend("torch", lambda spec, threads=2, **kw: TorchDecider(spec.split(":", 1)[1], threads))
for _name in ("vlm", "vlm-nocot", "vllm", "vllm-nocot"):  # transformers is heavy
    register_backend(_name, "refineany3d.vlm.backend:vlm_factory")
register_backend("gated", "refineany3d.refine.backends.gated:make_gated", inner_spec=lambda t: t.partition("@")[0])
register_backend("fusion", "refineany3d.refine.backends.fusion:make_fusion")
register_backend("regressor", "refineany3d.refine.backends.fusion:make_regressor")
register_backend("gainhead", "refineany3d.refine.gainhead:make_gain_head")
register_backend("vgainhead", "refineany3d.refine.visualhead:make_visual_gain_head")
register_backend(
    "ground", "refineany3d.refine.backends.overlay:make_ground_overlay", inner_spec=lambda t: t.partition(",")[2]
)

__all__ = [
    "AlwaysOkDecider",
    "BACKENDS",
    "BackendError",
    "GeometricFitDecider",
    "OnnxDecider",
    "OracleDecider",
    "RandomDecider",
    "TorchDecider",
    "fit_depth",
    "has_prefix",
    "make_decider",
    "register_backend",
    "spec_model_path",
]

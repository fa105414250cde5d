"""The backend registry: names -> factories, and `make_decider(spec)`.

It imports no backend: the package (refineany3d.refine.backends) registers the built-in ones,
the heavy or optional ones (VLM, gate, scene backends) as "module:function" strings imported on
first use, and a plug-in joins with `register_backend(name, factory)` (detectron2's pattern) or,
installed as a distribution, with an entry point in the group refineany3d.backends
(refineany3d.plugins), so a backend module may import `make_decider` from here without an
import circle.

A factory is called as factory(spec, threads=..., seed=...) -> Decider; a name may be followed by
':' and an argument that its factory parses (e.g. "vlm:PATH").
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Union

from ...errors import RefineAny3DError
from ...plugins import BACKEND_GROUP, installed, resolve
from ..base import Decider

Factory = Callable[..., Decider]
BACKENDS: dict[str, Union[Factory, str]] = {}


class BackendError(RefineAny3DError, ValueError):
    """An unknown backend spec."""


INNER_SPECS: dict[str, Callable[[str], str]] = {}  # wrapper name -> its argument's inner backend spec


def register_backend(name: str, factory: Union[Factory, str], inner_spec: Callable[[str], str] | None = None) -> None:
    """Add a backend under a name the CLI and stages accept: a callable, or "package.module:function"
    imported when the name is first used. A wrapper whose argument is not just a model path names
    the backend it wraps with `inner_spec(argument) -> spec` (so spec_model_path finds its model)."""
    if name in BACKENDS:
        raise ValueError(f"backend {name!r} is already registered")
    BACKENDS[name] = factory
    if inner_spec is not None:
        INNER_SPECS[name] = inner_spec


def factory_of(name: str) -> Factory:
    """The callable behind a registered name (a lazy "module:function" entry is imported now)."""
    f = BACKENDS[name]
    if isinstance(f, str):
        f = BACKENDS[name] = resolve(f)
    return f


_JOINED: list[bool] = []  # the installed plug-ins are scanned once per process


def join_installed_plugins() -> None:
    """Register the backends that installed distributions declare (entry points group
    refineany3d.backends; refineany3d.plugins), once; a name already taken keeps its backend."""
    if _JOINED:
        return
    _JOINED.append(True)
    for name, target in installed(BACKEND_GROUP).items():
        BACKENDS.setdefault(name, target)


def has_prefix(spec: str) -> bool:
    """'name:arg' (e.g. 'vlm-nocot:models/refiner', 'gated:models/decision.onnx'), not a plain path."""
    return ":" in spec and not Path(spec).exists()


def spec_model_path(spec: str) -> Path:
    """The model file or folder a spec names: 'vlm-nocot:models/refiner' -> models/refiner; for a
    wrapper registered with `inner_spec`, the model of the backend it wraps."""
    if not has_prefix(spec):
        return Path(spec)
    name, target = spec.split(":", 1)
    return spec_model_path(INNER_SPECS[name](target)) if name in INNER_SPECS else Path(target)


def make_decider(spec: str, threads: int = 2, seed: int = 0) -> Decider:
    """A backend from a name ('geometric', 'always-ok', 'random', 'oracle', 'name:arg') or a
    model path (*.onnx -> onnxruntime; *.pt or a folder with decision.pt -> torch)."""
    name = spec.split(":", 1)[0] if has_prefix(spec) else spec
    if name not in BACKENDS:
        join_installed_plugins()
    if name in BACKENDS:
        return factory_of(name)(spec, threads=threads, seed=seed)
    path = Path(spec)
    if path.suffix == ".onnx":
        return factory_of("onnx")(f"onnx:{path}", threads=threads, seed=seed)
    if path.suffix == ".pt" or (path / "decision.pt").is_file():
        return factory_of("torch")(f"torch:{path}", threads=threads, seed=seed)
    known = ", ".join(sorted(BACKENDS))
    raise BackendError(
        f"unknown decision backend {spec!r}: give a backend name ({known}) or a model path "
        "(.onnx, .pt, or a folder with decision.pt)"
    )


__all__ = [
    "BACKENDS",
    "BackendError",
    "Factory",
    "factory_of",
    "has_prefix",
    "make_decider",
    "register_backend",
    "spec_model_path",
]

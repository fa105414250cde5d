"""`gated:MODEL`: a CNN decision model behind its val-calibrated abstention gate (a decode rule
of the STAND-IN; the calibration is refineany3d.experiments.gate, stage calibrate_gate).

The model's own decode takes the argmax direction; the gate keeps an argmax move only when the
model gives that direction probability >= tau (read from `<model>.gate.json`), else it answers
<depth_ok>. tau = 1.01 is "never move". A gate file with `tau_by_dataset` gives each sub-dataset
its own tau (the query's `dataset`; `tau` for any other): a per-object abstention rule.

    make_decider("gated:models/decision_coupled.onnx")   # reads models/decision_coupled.onnx.gate.json
    make_decider("gated:models/seed1.onnx@data/gates/seed1.gate.json")   # a gate file kept elsewhere
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from ...actions import Action, Direction
from ...errors import DataError
from ...render import crop_of
from ..base import Decision, Query


class GatedDecider:
    """Wraps a CNN decider (one with `logits(x)` and `input_size`): argmax move only if p >= tau."""

    def __init__(self, inner, tau: float, tau_by_dataset: dict[str, float] | None = None):
        if not hasattr(inner, "logits"):
            raise ValueError(f"the gate needs a decider with logits (the CNN ones), got {inner.name}")
        self.inner, self.tau = inner, float(tau)
        self.by_dataset = {str(k): float(v) for k, v in (tau_by_dataset or {}).items()}
        self.crop = crop_of(inner)  # the inner model's training crops
        self.name = f"{inner.name}+gate" + ("-per-dataset" if self.by_dataset else f"{self.tau:.2f}")

    def prepare_image(self, objects) -> None:
        """The inner model's per-image preparation (a scene-aware model's ground fit), if it has one."""
        hook = getattr(self.inner, "prepare_image", None)
        if hook is not None:
            hook(objects)

    def tau_of(self, q: Query) -> float:
        return self.by_dataset.get(q.dataset, self.tau)

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        from ...decision.codec import decode, softmax

        out = []
        for i in range(0, len(queries), self.inner.batch_size):
            chunk = queries[i : i + self.inner.batch_size]
            d, m = self.inner.logits(*self.inner.inputs(chunk))  # (B, 3), (B, 3)
            p = softmax(d)  # (B, 3) closer / ok / farther
            for q, a, pr in zip(chunk, decode(d, m), p):
                keep = a.direction is Direction.OK or pr[int(a.direction) + 1] >= self.tau_of(q)
                out.append(Decision(a if keep else Action(Direction.OK)))
        return out


def gate_path(model: str | Path) -> Path:
    return Path(f"{model}.gate.json")


def make_gated(spec: str, threads: int = 2, **_) -> GatedDecider:
    """`gated:<model>`: the model's decider behind its calibrated gate (<model>.gate.json);
    `gated:<model>@<gate file>`: behind the gate in that file (a gate written by another stage)."""
    from .registry import make_decider

    model, _, gate = spec.split(":", 1)[1].partition("@")
    path = Path(gate) if gate else gate_path(model)
    if not path.is_file():
        raise DataError(path, None, "no calibrated gate for this model (run the calibrate_gate stage)")
    raw = json.loads(path.read_text())
    return GatedDecider(make_decider(model, threads=threads), float(raw["tau"]), raw.get("tau_by_dataset"))


__all__ = ["GatedDecider", "gate_path", "make_gated"]

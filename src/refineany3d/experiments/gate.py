"""A calibrated abstention gate for the CNN decision models (a decode rule of the STAND-IN).

The decision model's own decode takes the argmax direction. Under the detector's coupled errors
its confident moves are often wrong (metrics/closed_set.json, `shift`), and every wrong move is
spent as a metric error. The gate keeps an argmax move only when the model gives that
direction probability >= tau, else it answers <depth_ok> (no move): the model abstains where
it is unsure, as the paper's VLM does (37.8 % of objects left unchanged).

tau is CALIBRATED ON THE VALIDATION SPLIT (the detector's val predictions against val GT; never
the test files): the tau of a grid with the best val AP3D, written beside the model as
`<model>.gate.json` by the `calibrate_gate` stage. tau = 1.01 is "never move" (AP3D unchanged),
so the calibrated gate cannot do worse than the detector on val.

    make_decider("gated:models/decision_coupled.onnx")   # reads models/decision_coupled.onnx.gate.json

refineany3d.refine.backends registers the name "gated" (imported from here on first use).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from ..actions import Action, Direction
from ..errors import DataError
from ..refine.base import Decision, Query

GRID = (0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 1.01)


class GatedDecider:
    """Wraps a CNN decider (one with `logits(x)` and `input_size`): argmax move only if p >= tau."""

    def __init__(self, inner, tau: float):
        if not hasattr(inner, "logits"):
            raise ValueError(f"the gate needs a decider with logits (the CNN ones), got {inner.name}")
        self.inner, self.tau = inner, float(tau)
        self.name = f"{inner.name}+gate{self.tau:.2f}"

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        from ..decision.codec import decode, preprocess

        out = []
        for i in range(0, len(queries), self.inner.batch_size):
            x = preprocess([q.image for q in queries[i:i + self.inner.batch_size]], self.inner.input_size)
            d, m = self.inner.logits(x)
            p = np.exp(d - d.max(axis=1, keepdims=True))
            p /= p.sum(axis=1, keepdims=True)  # (B, 3) closer / ok / farther
            for a, pr in zip(decode(d, m), p):
                keep = a.direction is Direction.OK or pr[int(a.direction) + 1] >= self.tau
                out.append(Decision(a if keep else Action(Direction.OK)))
        return out


def gate_path(model: str | Path) -> Path:
    return Path(f"{model}.gate.json")


def make_gated(spec: str, threads: int = 2, **_) -> GatedDecider:
    """`gated:<model>`: the model's decider behind its calibrated gate (<model>.gate.json)."""
    from ..refine.backends import make_decider

    model = spec.split(":", 1)[1]
    path = gate_path(model)
    if not path.is_file():
        raise DataError(path, None, "no calibrated gate for this model (run the calibrate_gate stage)")
    return GatedDecider(make_decider(model, threads=threads), float(json.loads(path.read_text())["tau"]))


def calibrate_gate(model: str, val, preds: list[dict], groups: dict, t_max: int = 2, chunk: int = 256,
                   grid: Sequence[float] = GRID, threads: int = 2) -> dict:
    """Val AP3D for each tau of the grid; the best tau (the smallest among ties)."""
    from ..refine.backends import make_decider
    from .common import ap3d, refine_all, refined_predictions

    inner = make_decider(model, threads=threads)
    base = ap3d(val, preds, groups)["overall"]["AP3D"]
    scores = {}
    for tau in grid:
        dec = GatedDecider(inner, tau)
        res = refine_all(val, preds, dec, t_max, None, chunk)
        scores[f"{tau:.2f}"] = ap3d(val, refined_predictions(preds, res, dec.name), groups)["overall"]["AP3D"]
    best = max(grid, key=lambda t: (scores[f"{t:.2f}"], -t))
    return {"model": model, "backend": inner.name, "tau": float(best), "val_AP3D_detector": base,
            "val_AP3D_by_tau": scores, "val_AP3D_best": scores[f"{best:.2f}"],
            "note": "tau calibrated on the val split (detector val predictions vs val GT); 1.01 = never move"}


def calibrate_models(models: list[str], val_files: list[Path], image_root: str | Path, det_dir: str | Path, groups: dict,
                     t_max: int, chunk: int, metrics_out: str | Path | None = None, threads: int = 2,
                     grid: Sequence[float] = GRID) -> dict:
    """The `calibrate_gate` stage: a gate per model -> <model>.gate.json (+ a metrics summary)."""
    from ..io.atomic import atomic_write_json
    from .closed_set import load_predictions
    from .common import TestSet

    val = TestSet.load(val_files, image_root)
    preds = load_predictions(val, Path(det_dir))
    out = {}
    for model in models:
        rec = calibrate_gate(model, val, preds, groups, t_max, chunk, grid, threads)
        atomic_write_json(gate_path(model), rec, indent=1)
        out[model] = rec
    if metrics_out:
        atomic_write_json(metrics_out, out, indent=1)
    return out


__all__ = ["GRID", "GatedDecider", "calibrate_gate", "calibrate_models", "gate_path", "make_gated"]

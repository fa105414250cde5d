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

`calibrate_gate_by_dataset` (calibrate_gate --by-dataset) chooses one tau PER SUB-DATASET, each the
best of that sub-dataset's val AP3D, and keeps it only where the paired image-bootstrap lower bound
of the val gain is >= 0 (else that sub-dataset never moves): issue 12's per-object abstention rule.

The gated decider itself is refineany3d.refine.backends.gated (the backend name "gated").
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..refine.backends.gated import GatedDecider, gate_path, make_gated

GRID = (0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 1.01)
NEVER_TAU = 1.01


def gated_runs(inner, val, preds: list[dict], grid: Sequence[float], t_max: int, chunk: int) -> dict:
    """{tau: the val predictions refined by the model behind a gate at tau}, one refinement per tau."""
    from .common import refine_all, refined_predictions

    out = {}
    for tau in grid:
        dec = GatedDecider(inner, tau)
        out[tau] = refined_predictions(preds, refine_all(val, preds, dec, t_max, None, chunk), dec.name)
    return out


def calibrate_gate(
    model: str,
    val,
    preds: list[dict],
    groups: dict,
    t_max: int = 2,
    chunk: int = 256,
    grid: Sequence[float] = GRID,
    threads: int = 2,
) -> dict:
    """Val AP3D for each tau of the grid; the best tau (the smallest among ties)."""
    from ..refine.backends import make_decider
    from .common import ap3d

    inner = make_decider(model, threads=threads)
    base = ap3d(val, preds, groups)["overall"]["AP3D"]
    runs = gated_runs(inner, val, preds, grid, t_max, chunk)
    scores = {f"{tau:.2f}": ap3d(val, runs[tau], groups)["overall"]["AP3D"] for tau in grid}
    best = max(grid, key=lambda t: (scores[f"{t:.2f}"], -t))
    return {
        "model": model,
        "backend": inner.name,
        "tau": float(best),
        "val_AP3D_detector": base,
        "val_AP3D_by_tau": scores,
        "val_AP3D_best": scores[f"{best:.2f}"],
        "note": "tau calibrated on the val split (detector val predictions vs val GT); 1.01 = never move",
    }


def pick_taus(scores: dict[str, dict[str, float]], grid: Sequence[float]) -> dict[str, float]:
    """{dataset: tau of its best val AP3D}, the LARGEST tau among ties (the fewer moves)."""
    names = next(iter(scores.values())).keys()
    return {n: float(max(grid, key=lambda t, n=n: (scores[f"{t:.2f}"][n], t))) for n in names}


def gated_by_dataset(val, preds: list[dict], refined: dict[float, list[dict]], taus: dict[str, float]) -> list[dict]:
    """The val predictions, each refined under its own sub-dataset's tau."""
    ds = [val.name_of(val.owner[int(p["image_id"])]) for p in preds]
    return [refined[taus[d]][i] for i, d in enumerate(ds)]


def calibrate_gate_by_dataset(
    model: str,
    val,
    preds: list[dict],
    t_max: int = 2,
    chunk: int = 256,
    grid: Sequence[float] = GRID,
    threads: int = 2,
    n_boot: int = 500,
    seed: int = 0,
) -> dict:
    """Per sub-dataset: the tau of the grid with the best val AP3D, kept only where the paired
    image-bootstrap CI of the val gain has lo >= 0 (else 1.01, never move)."""
    from ..eval.bootstrap import paired_bootstrap
    from ..refine.backends import make_decider
    from .common import ap3d

    inner = make_decider(model, threads=threads)
    refined = gated_runs(inner, val, preds, grid, t_max, chunk)
    scores = {f"{t:.2f}": {n: r["AP3D"] for n, r in ap3d(val, refined[t])["per_dataset"].items()} for t in grid}
    taus = pick_taus(scores, grid)
    names = [val.name_of(k) for k in range(len(val.datasets))]
    ci = paired_bootstrap(val.datasets, preds, gated_by_dataset(val, preds, refined, taus), n_boot, seed, names=names)
    never = {n for n in taus if (ci.get(n) or {}).get("lo") is None or ci[n]["lo"] < 0}
    final = {n: (NEVER_TAU if n in never else t) for n, t in taus.items()}
    return {
        "model": model,
        "backend": inner.name,
        "tau": NEVER_TAU,
        "tau_by_dataset": final,
        "best_tau_by_dataset": taus,
        "val_AP3D_by_tau": scores,
        "val_delta_ci": {n: ci.get(n) for n in names},
        "never_move": sorted(never),
        "note": "per sub-dataset tau on the val split (largest tau among ties); a sub-dataset whose val gain has a "
        "bootstrap lower bound < 0 never moves (tau 1.01); `tau` = any other sub-dataset (never move)",
    }


def calibrate_models(
    models: list[str],
    val_files: list[Path],
    image_root: str | Path,
    det_dir: str | Path,
    groups: dict,
    t_max: int,
    chunk: int,
    metrics_out: str | Path | None = None,
    threads: int = 2,
    grid: Sequence[float] = GRID,
    by_dataset: bool = False,
    n_boot: int = 500,
    seed: int = 0,
) -> dict:
    """The `calibrate_gate` stage: a gate per model -> <model>.gate.json (+ a metrics summary);
    by_dataset: one tau per sub-dataset behind the val bootstrap check (calibrate_gate_by_dataset)."""
    from ..io.atomic import atomic_write_json
    from .closed_set import load_predictions
    from .common import TestSet

    val = TestSet.load(val_files, image_root)
    preds = load_predictions(val, Path(det_dir))
    out = {}
    for model in models:
        if by_dataset:
            rec = calibrate_gate_by_dataset(model, val, preds, t_max, chunk, grid, threads, n_boot, seed)
        else:
            rec = calibrate_gate(model, val, preds, groups, t_max, chunk, grid, threads)
        atomic_write_json(gate_path(model), rec, indent=1)
        out[model] = rec
    if metrics_out:
        atomic_write_json(metrics_out, out, indent=1)
    return out


__all__ = [
    "GRID",
    "NEVER_TAU",
    "GatedDecider",
    "calibrate_gate",
    "calibrate_gate_by_dataset",
    "calibrate_models",
    "gate_path",
    "make_gated",
    "pick_taus",
]

"""Experiment (c), convergence (paper App. "Inference Analysis"): AP3D after exactly K refinement
steps (K = 0..4, no self-termination; K = 0 is the detector), and under self-termination
(T_max) the share of objects exiting at the 1st call / 2nd call / the cap and the mean calls per
object (paper, KITTI val: 37.8 / 46.4 / 15.8 %, 1.62 calls).

One forced run of max(K) steps gives every K: the loop records the depth after each step.
Output: metrics/convergence.json, plots/experiments/convergence.csv.
"""

from __future__ import annotations

from pathlib import Path

from ..io.atomic import atomic_write_json, atomic_write_text
from .closed_set import display_name, load_predictions, make_backends, stand_in_note, termination
from .common import TestSet, ap3d, refine_all, refined_predictions

PAPER = {
    "exit_1st_call_pct": 37.8,
    "exit_2nd_call_pct": 46.4,
    "cap_pct": 15.8,
    "mean_calls": 1.62,
    "source": "paper App. Inference Analysis (VLM on MonoCoP, KITTI val)",
}


def sweep(test: TestSet, preds: list[dict], decider, ks: list[int], cfg, progress: bool) -> list[dict]:
    """AP3D after K forced steps for each K."""
    k_max = max(ks)
    results = refine_all(test, preds, decider, k_max, k_max, cfg.chunk, progress) if k_max > 0 else None
    curve = []
    for k in sorted(ks):
        p = preds if k == 0 else refined_predictions(preds, results, decider.name, step=k)
        res = ap3d(test, p, cfg.groups)
        curve.append({"K": k, **res["overall"], "per_dataset": {n: v["AP3D"] for n, v in res["per_dataset"].items()}})
    return curve


def run_convergence(
    cfg, det_dir: str | Path, metrics_dir: str | Path, plots_dir: str | Path, progress: bool = True
) -> dict:
    from ..detector.train import expand_globs

    test = TestSet.load(expand_globs(cfg.test), cfg.image_root)
    preds = load_predictions(test, Path(det_dir))
    backends, skipped = make_backends(
        cfg.convergence_backends, [b for b in cfg.convergence_backends if b in cfg.optional], cfg.threads
    )
    record = {
        "experiment": "convergence",
        "t_max": cfg.t_max,
        "K": sorted(cfg.convergence_k),
        "paper": PAPER,
        "predictions": len(preds),
        "skipped_backends": skipped,
        "backends": {},
    }
    for spec, decider in backends:
        selfterm = refine_all(test, preds, decider, cfg.t_max, None, cfg.chunk, progress)
        record["backends"][spec] = {
            "backend": display_name(spec, decider),
            "stand_in": stand_in_note(decider.name),
            "curve": sweep(test, preds, decider, cfg.convergence_k, cfg, progress),
            "self_termination": termination(selfterm),
        }
    atomic_write_json(Path(metrics_dir) / "convergence.json", record, indent=1)
    rows = ["K,backend,AP3D"] + [
        f"{c['K']},{b['backend'].replace(',', ';')},{'' if c['AP3D'] is None else c['AP3D']}"
        for b in record["backends"].values()
        for c in b["curve"]
    ]
    atomic_write_text(Path(plots_dir) / "experiments" / "convergence.csv", "\n".join(rows) + "\n")
    return record


__all__ = ["PAPER", "run_convergence", "sweep"]

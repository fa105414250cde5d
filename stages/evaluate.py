"""DVC stages `evaluate_<experiment>`: the project's experiments, each a function of (params, args)
that calls ONE library function and returns its one-line summary. dvc.yaml runs each as its own
stage (`--only <experiment>`, with its own deps), so that a change reruns only the experiments it
touches; without --only all run in turn.

    python -m stages.evaluate [--params params.yaml] --metrics metrics --plots plots [--only refine3d ...]
        [--detections data/detections] [--detector-model models/detector] [--autolabels data/autolabels]
        [--retrain data/retrain] [--refined data/refined]      (what the chosen experiments read: NEEDS)

Experiments:
* refine3d - the Refine3D benchmark (paper §5.1) for every backend in refine3d.backends on every
  split in refine3d.splits (Standard, Novel Category, Novel Camera of the embedded synthetic data;
  the real KITTI frames, perturbed GT = sim-to-real) -> metrics/refine3d.json,
  metrics/refine3d_confusion.json, plots/refine3d/confusion_<backend>.png.
* refine3d_cot - the same for refine3d.cot_backends (the tiny VLM's CoT twin, stage evaluate_refine3d_cot)
  -> metrics/refine3d_cot.json, metrics/refine3d_cot_confusion.json, plots/refine3d_cot/.
* closed_set - the detector's test predictions refined by every experiments.backends backend:
  Omni3D AP3D before / after, KITTI R40 of the street set, self-termination, the shift study
  -> metrics/closed_set.json, plots/experiments/*.csv, plots/gallery/.
* autolabel - AP3D of the detector trained on GT / auto-labels / refined auto-labels, per seed of
  autolabel.retrain_seeds (stages detect, autolabel, retrain), the labels' own quality before /
  after refinement -> metrics/autolabel.json.
* convergence - forced K = 0..4 AP3D curve and the self-termination shares -> metrics/convergence.json.
* oracle - GT dims / rotation / depth and the auto-labeler's depth swapped in -> metrics/oracle.json.
Add an experiment by appending (name, function) to EXPERIMENTS.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from refineany3d.config import Params


def refine3d_experiment(params: Params, args: argparse.Namespace) -> str:
    from refineany3d.experiments.refine3d import evaluate_refine3d

    table = evaluate_refine3d(params.refine3d, params.filter, params.perturb, args.metrics, args.plots / "refine3d")
    cells = sum(len(v) for v in table.values())
    splits = len(params.refine3d.splits)
    return f"refine3d: {len(table)} backends x {splits} splits ({cells} cells) -> {args.metrics}/refine3d.json"


def _detector_run(args: argparse.Namespace) -> dict | None:
    import json

    path = args.detector_model / "run.json"
    return json.loads(path.read_text()) if path.is_file() else None


def closed_set_experiment(params: Params, args: argparse.Namespace) -> str:
    """(a) detector -> refine -> AP3D before / after per backend, KITTI R40, the shift study."""
    from refineany3d.experiments.closed_set import run_closed_set

    r = run_closed_set(
        params.experiments,
        args.detections,
        args.metrics,
        args.plots,
        _detector_run(args),
        n_boot=params.scene.n_boot,
        seed=params.scene.seed,
    )
    rows = [
        f"{b['backend']} {b['after']['overall']['AP3D']} ({b['delta']['AP3D']:+.2f})" for b in r["backends"].values()
    ]
    return (
        f"closed_set: detector AP3D {r['before']['overall']['AP3D']} -> {'; '.join(rows)}"
        f" -> {args.metrics}/closed_set.json"
    )


def autolabel_experiment(params: Params, args: argparse.Namespace) -> str:
    """(b) the detector retrained on GT / auto-labels / refined auto-labels -> AP3D on test."""
    from refineany3d.detector.train import expand_globs
    from refineany3d.experiments.autolabel import run_autolabel_experiment

    r = run_autolabel_experiment(
        params.experiments,
        args.detections,
        args.retrain,
        args.autolabels,
        args.refined / "autolabels",
        expand_globs(params.detector.train),
        params.autolabel.refine_backend,
        args.metrics,
    )
    ap = {k: v["ap3d"]["overall"]["AP3D"] for k, v in r["detectors"].items()}
    return (
        f"autolabel: AP3D trained on GT {ap['gt']}, auto-labels {ap['autolabel']}, refined {ap['refined_autolabel']}"
        f" -> {args.metrics}/autolabel.json"
    )


def convergence_experiment(params: Params, args: argparse.Namespace) -> str:
    """(c) forced K = 0..4 -> AP3D; self-termination shares and mean calls."""
    from refineany3d.experiments.convergence import run_convergence

    r = run_convergence(params.experiments, args.detections, args.metrics, args.plots)
    rows = [
        f"{b['backend']}: "
        + " ".join(f"K{c['K']} {c['AP3D']}" for c in b["curve"])
        + f", exits {b['self_termination']['exit_1st_call_pct']}/{b['self_termination']['exit_2nd_call_pct']}/"
        f"{b['self_termination']['cap_pct']} %, {b['self_termination']['mean_calls']} calls"
        for b in r["backends"].values()
    ]
    return f"convergence: {'; '.join(rows)} -> {args.metrics}/convergence.json"


def oracle_experiment(params: Params, args: argparse.Namespace) -> str:
    """(d) GT dims / rotation / depth, and the auto-labeler's depth, swapped into the predictions."""
    from refineany3d.experiments.oracle import run_oracle

    r = run_oracle(params.experiments, params.autolabel, args.detections, args.metrics)
    return "oracle: " + ", ".join(f"{k} {v['AP3D']}" for k, v in r["rows"].items()) + f" -> {args.metrics}/oracle.json"


def refine3d_cot_experiment(params: Params, args: argparse.Namespace) -> str:
    """Refine3D of refine3d.cot_backends (the tiny VLM's CoT twin) on the same splits."""
    from dataclasses import replace

    from refineany3d.experiments.refine3d import evaluate_refine3d

    if not params.refine3d.cot_backends:
        return "refine3d_cot: skipped (refine3d.cot_backends is empty)"
    r = params.refine3d
    caps = {k: v for k, v in r.backend_max_objects.items() if k in r.cot_backends}
    cfg = replace(r, backends=list(r.cot_backends), optional=[], backend_max_objects=caps)
    table = evaluate_refine3d(
        cfg, params.filter, params.perturb, args.metrics, args.plots / "refine3d_cot", name="refine3d_cot"
    )
    return f"refine3d_cot: {', '.join(table)} x {len(cfg.splits)} splits -> {args.metrics}/refine3d_cot.json"


EXPERIMENTS: list[tuple[str, Callable[[Params, argparse.Namespace], str]]] = [
    ("refine3d", refine3d_experiment),
    ("refine3d_cot", refine3d_cot_experiment),
    ("closed_set", closed_set_experiment),
    ("autolabel", autolabel_experiment),
    ("convergence", convergence_experiment),
    ("oracle", oracle_experiment),
]
# the inputs each experiment reads (dvc.yaml passes exactly these, and lists them as deps)
NEEDS = {
    "refine3d": (),
    "refine3d_cot": (),
    "closed_set": ("detections", "detector_model"),
    "autolabel": ("detections", "autolabels", "retrain", "refined"),
    "convergence": ("detections",),
    "oracle": ("detections",),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--plots", type=Path, required=True)
    ap.add_argument("--detections", type=Path, help="the detect stage's predictions")
    ap.add_argument("--detector-model", type=Path, help="the detect stage's model")
    ap.add_argument("--autolabels", type=Path, help="the autolabel stage's output")
    ap.add_argument("--retrain", type=Path, help="the retrain stage's output")
    ap.add_argument("--refined", type=Path, help="the refine stage's output")
    ap.add_argument("--only", nargs="+", choices=[name for name, _ in EXPERIMENTS], help="run only these experiments")
    args = ap.parse_args()
    chosen = [(name, fn) for name, fn in EXPERIMENTS if args.only is None or name in args.only]
    for name, _ in chosen:
        missing = [f"--{k.replace('_', '-')}" for k in NEEDS[name] if getattr(args, k) is None]
        if missing:
            ap.error(f"experiment {name} needs {' '.join(missing)}")
    params = Params.from_yaml(args.params)
    for _, fn in chosen:
        print(f"evaluate: {fn(params, args)}")


if __name__ == "__main__":
    main()

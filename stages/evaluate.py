"""DVC stage `evaluate`: the project's experiments, each a function of (params, args) that calls
ONE library function and returns its one-line summary. Run all, or some with --only.

    python -m stages.evaluate [--params params.yaml] [--metrics metrics] [--plots plots] [--only refine3d ...]

Experiments:
* refine3d - the Refine3D benchmark (paper §5.1) for every backend in refine3d.backends on every
  split in refine3d.splits (Standard, Novel Category, Novel Camera of the embedded synthetic data;
  the real KITTI frames, perturbed GT = sim-to-real) -> metrics/refine3d.json,
  metrics/refine3d_confusion.json, plots/refine3d/confusion_<backend>.png.
Add an experiment by appending (name, function) to EXPERIMENTS.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from refineany3d.config import Params


def refine3d_experiment(params: Params, args: argparse.Namespace) -> str:
    from refineany3d.refine3d import evaluate_refine3d

    table = evaluate_refine3d(params.refine3d, params.filter, params.perturb, args.metrics, args.plots / "refine3d")
    cells = sum(len(v) for v in table.values())
    return f"refine3d: {len(table)} backends x {len(params.refine3d.splits)} splits ({cells} cells) -> {args.metrics}/refine3d.json"


EXPERIMENTS: list[tuple[str, Callable[[Params, argparse.Namespace], str]]] = [
    ("refine3d", refine3d_experiment),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--metrics", type=Path, default=Path("metrics"))
    ap.add_argument("--plots", type=Path, default=Path("plots"))
    ap.add_argument("--only", nargs="+", choices=[name for name, _ in EXPERIMENTS], help="run only these experiments")
    args = ap.parse_args()
    params = Params.from_yaml(args.params)
    for name, fn in EXPERIMENTS:
        if args.only is None or name in args.only:
            print(f"evaluate: {fn(params, args)}")


if __name__ == "__main__":
    main()

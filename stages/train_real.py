"""DVC stage `train_real`: the decision model trained on the synthetic samples mixed with the real
annotations' samples against its synthetic-only twin (same budget and seed), both scored on the
held-out real frames and the synthetic Standard split -> models/real_training/<twin>_seed<s>/,
metrics/real_training.json (refineany3d.experiments.real_training).

    python -m stages.train_real [--params params.yaml] --samples data/samples.parquet --crops data/crops
        --real-samples data/real/samples.parquet --real-crops data/real/crops
        [--reference models/decision.onnx] --out models/real_training --metrics metrics/real_training.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.real_training import run_real_training


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--real-samples", type=Path, required=True)
    ap.add_argument("--real-crops", type=Path, required=True)
    ap.add_argument("--reference", type=Path, default=None, help="a model scored beside the twins (the pipeline's)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    paths = {k: getattr(args, k) for k in ("samples", "crops", "real_samples", "real_crops", "reference")}
    res = run_real_training(Params.from_yaml(args.params), paths, args.out, args.metrics)
    print(summary_line(res, args.metrics))


def summary_line(res: dict, metrics: Path) -> str:
    """The stage's one-line summary: every twin's mean real-test DirAcc and its verdict."""
    s = res["summary"]
    twins = ", ".join(f"{t} {s[t]['real_test']['DirAcc']['mean']:.1f} ({v})" for t, v in res["verdicts"].items())
    return (
        f"train_real (CNN stand-in): real test DirAcc, mean of {len(res['paired_minus_synthetic_DirAcc']['mixed'])} "
        f"seeds: synthetic {s['synthetic']['real_test']['DirAcc']['mean']:.1f}, {twins}; "
        f"{res['seconds']:.0f} s -> {metrics}"
    )


if __name__ == "__main__":
    main()

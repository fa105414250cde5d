"""DVC stage `train_decision`: train the small CNN decision model (the paper's lightweight
discriminative action classifier; the CPU stand-in for the VLM) on the perturbation samples,
rendered on the fly -> models/decision/{decision.pt, run.json}.

    python -m stages.train_decision [--params params.yaml] --samples data/samples.parquet
        --crops data/crops --out models/decision
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.decision.train import train_decision


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    run = train_decision(p.decision, args.samples, args.out, args.crops, crop=p.perturb.crop)
    b = run["best"]
    print(
        f"train_decision (CNN stand-in for the VLM): {run['train']['samples']} train / {run['val']['samples']} val "
        f"samples, best epoch {b['epoch']}: val DirAcc {b['DirAcc']:.1f} FullAcc {b['FullAcc']:.1f}, "
        f"{run['seconds']:.0f} s on {run['threads']} threads -> {args.out}"
    )


if __name__ == "__main__":
    main()

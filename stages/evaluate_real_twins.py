"""DVC stage `evaluate_real_twins`: the decision-model twins of stage train_real on the synthetic
Refine3D splits novel_category and novel_camera, each against its seed's synthetic-only twin ->
metrics/real_training_synthetic.json (refineany3d.experiments.real_training.run_twin_splits).

    python -m stages.evaluate_real_twins [--params params.yaml] --models models/real_training
        --metrics metrics/real_training_synthetic.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.real_training import run_twin_splits


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    res = run_twin_splits(Params.from_yaml(args.params), args.models, args.metrics)
    cells = "; ".join(
        f"{name} " + ", ".join(f"{sp} {r[sp]['DirAcc']:.1f}" for sp in r) for name, r in res["rows"].items()
    )
    print(f"evaluate_real_twins: DirAcc {cells} -> {args.metrics}")


if __name__ == "__main__":
    main()

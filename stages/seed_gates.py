"""DVC stage `scenecnn_seed_gates`: every seed of a seeds stage (here scenecnn_seeds) behind a
per-sub-dataset gate of its own fitted on val, its gated row scored once on the closed set, seed 0's
from its evaluate stage (refineany3d.experiments.detbox_seeds.gate_seeds; issue 12's seed protocol for
the gated row) -> data/scenecnn_seed_gates/ (the gate files, the run's files), the metrics file.

    python -m stages.seed_gates [--params params.yaml] --seeds metrics/scenecnn_seeds.json \
        --seed0 metrics/scenecnn_eval.json --detections data/detections --out data/scenecnn_seed_gates \
        --metrics metrics/scenecnn_seed_gates.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.detbox_seeds import gate_seeds
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    for name in ("seeds", "seed0", "detections", "out", "metrics"):
        ap.add_argument(f"--{name}", type=Path, required=True)
    args = ap.parse_args()
    r = gate_seeds(Params.from_yaml(args.params), args.seeds, args.seed0, args.detections, args.out)
    atomic_write_json(args.metrics, r, indent=1)
    s = r["summary"]
    cells = ", ".join(f"seed {k} {v['delta']['AP3D']:+.2f}" for k, v in r["closed_set"].items())
    print(f"seed_gates: gated closed-set ΔAP3D {cells}; mean {s['mean']:+.2f} sd {s['sd']} -> {args.metrics}")


if __name__ == "__main__":
    main()

"""DVC stage `detbox_seeds`: further training seeds (detbox.extra_seeds) of the detector-box decision
CNN, each scored once on the closed set, with seed 0 from evaluate_detbox
(refineany3d.experiments.detbox_seeds; issue 12's seed protocol) -> models/decision_det_seeds/,
data/detbox_seeds/, metrics/detbox_seeds.json.

    python -m stages.detbox_seeds [--params params.yaml] --samples data/samples.parquet --crops data/crops \
        --detbox data/detbox --detections data/detections --seed0 metrics/detbox_eval.json \
        --seed0-train metrics/detbox.json --models models/decision_det_seeds --out data/detbox_seeds \
        --metrics metrics/detbox_seeds.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.detbox_seeds import run_detbox_seeds
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    for name in ("samples", "crops", "detbox", "detections", "seed0", "seed0-train", "models", "out", "metrics"):
        ap.add_argument(f"--{name}", type=Path, required=True)
    ap.add_argument("--scene", type=Path, help="the scene_samples folder: seeds of the scene-aware recipe")
    ap.add_argument("--fusion", type=Path, help="the fusion calibration the scene inputs were computed with")
    args = ap.parse_args()
    if (args.scene is None) != (args.fusion is None):
        ap.error("--scene and --fusion go together")
    r = run_detbox_seeds(
        Params.from_yaml(args.params),
        args.samples,
        args.crops,
        args.detbox,
        args.detections,
        args.seed0,
        args.seed0_train,
        args.models,
        args.out,
        scene=None if args.scene is None else (args.scene, args.fusion),
    )
    atomic_write_json(args.metrics, r, indent=1)
    s = r["summary"]
    cells = ", ".join(f"seed {k} {v['delta']['AP3D']:+.2f}" for k, v in r["closed_set"].items())
    print(
        f"{'scenecnn' if args.scene else 'detbox'}_seeds: closed-set ΔAP3D {cells}; mean {s['mean']:+.2f} "
        f"sd {s['sd']} -> {args.metrics}"
    )


if __name__ == "__main__":
    main()

"""DVC stages `calibrate_gate` and `calibrate_gate_detbox`: for each CNN decision model in
experiments.gate_models (or --models), the abstention threshold tau (move only when p(direction)
>= tau) with the best AP3D on the VAL split's detector predictions (refineany3d.experiments.gate;
--by-dataset: one per sub-dataset) -> <model>.gate.json, the metrics file. The backend
"gated:<model>" uses it.

    python -m stages.calibrate_gate [--params params.yaml] --detections data/detections --metrics metrics/gate.json
    python -m stages.calibrate_gate --models models/decision_det.onnx --by-dataset --detections data/detections \
        --metrics metrics/gate_detbox.json      (one tau per sub-dataset, val bootstrap check; gate.py)
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.gate import calibrate_models


def summary(r: dict) -> str:
    if "tau_by_dataset" in r:
        return f"{r['backend']}: tau by sub-dataset {r['tau_by_dataset']} (never move: {r['never_move'] or 'none'})"
    return f"{r['backend']}: tau {r['tau']:.2f} (val AP3D {r['val_AP3D_detector']} -> {r['val_AP3D_best']})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--models", nargs="+", help="the models to calibrate (default experiments.gate_models)")
    ap.add_argument("--by-dataset", action="store_true", help="one tau per sub-dataset, behind the val bootstrap check")
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    e = p.experiments
    out = calibrate_models(
        args.models or e.gate_models,
        expand_globs(p.detector.val),
        p.detector.image_root,
        args.detections,
        e.groups,
        e.t_max,
        e.chunk,
        args.metrics,
        e.threads,
        by_dataset=args.by_dataset,
        n_boot=p.scene.n_boot,
        seed=p.scene.seed,
    )
    rows = [summary(r) for r in out.values()]
    print(f"calibrate_gate: {'; '.join(rows)} -> {args.metrics}")


if __name__ == "__main__":
    main()

"""DVC stage `calibrate_gate`: for each CNN decision model in experiments.gate_models, the
abstention threshold tau (move only when p(direction) >= tau) with the best AP3D on the VAL
split's detector predictions (refineany3d.experiments.gate) -> <model>.gate.json, metrics/gate.json.
The backend "gated:<model>" uses it.

    python -m stages.calibrate_gate [--params params.yaml] --detections data/detections --metrics metrics/gate.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.gate import calibrate_models


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    e = p.experiments
    out = calibrate_models(
        e.gate_models,
        expand_globs(p.detector.val),
        p.detector.image_root,
        args.detections,
        e.groups,
        e.t_max,
        e.chunk,
        args.metrics,
        e.threads,
    )
    rows = [
        f"{r['backend']}: tau {r['tau']:.2f} (val AP3D {r['val_AP3D_detector']} -> {r['val_AP3D_best']})"
        for r in out.values()
    ]
    print(f"calibrate_gate: {'; '.join(rows)} -> {args.metrics}")


if __name__ == "__main__":
    main()

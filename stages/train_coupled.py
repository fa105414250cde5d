"""DVC stage `train_coupled`: the decision model (CNN stand-in for the VLM) trained on COUPLED
perturbations - the perturb stage's samples with the box's dims, orientation and projected
position also jittered by the detector's own errors on the val split, the target still the depth
correction (refineany3d.experiments.coupled; closes the shift of paper App. A.2) ->
data/samples_coupled.parquet, models/decision_coupled/, models/decision_coupled.onnx, metrics/coupled.json.

    python -m stages.train_coupled [--params params.yaml] --samples data/samples.parquet --crops data/crops
        --detections data/detections --out-samples data/samples_coupled.parquet
        --model models/decision_coupled --onnx models/decision_coupled.onnx --metrics metrics/coupled.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.coupled import train_coupled


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--out-samples", type=Path, required=True)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--onnx", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    r = train_coupled(
        Params.from_yaml(args.params),
        args.samples,
        args.crops,
        args.detections,
        args.out_samples,
        args.model,
        args.onnx,
        args.metrics,
    )
    c, b = r["samples"], r["train"]["best"]
    print(
        f"train_coupled: {c['jittered']} of {c['samples']} samples carry a detector residual ({c['target_changed']} "
        f"targets changed, {c['kept_depth_only']} kept depth-only); best epoch {b['epoch']}: val DirAcc "
        f"{b['DirAcc']:.1f} FullAcc {b['FullAcc']:.1f} -> {args.onnx}"
    )


if __name__ == "__main__":
    main()

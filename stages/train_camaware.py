"""DVC stage `train_camaware`: the camera-aware decision CNN (stand-in for the VLM), the
image-only model's paired twin with f-normalised ray channels, the crop's angular size and
log(d / s_obj) as inputs (refineany3d.experiments.camaware; issue 12, item 5) ->
models/decision_cam/, models/decision_cam.onnx, metrics/camaware.json.

    python -m stages.train_camaware [--params params.yaml] --samples data/samples.parquet --crops data/crops
        --model models/decision_cam --onnx models/decision_cam.onnx --metrics metrics/camaware.json
        [--twin models/decision/run.json]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.camaware import train_camaware


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--onnx", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--twin", type=Path, help="the image-only twin's run.json, compared on the same val objects")
    args = ap.parse_args()
    r = train_camaware(
        Params.from_yaml(args.params), args.samples, args.crops, args.model, args.onnx, args.metrics, args.twin
    )
    b, ch = r["train"]["best"], r["val_change"]
    vs = f" ({ch['DirAcc']:+.1f} / {ch['FullAcc']:+.1f} vs the image-only twin)" if ch else ""
    print(
        f"train_camaware: best epoch {b['epoch']}: val DirAcc {b['DirAcc']:.1f} FullAcc {b['FullAcc']:.1f}{vs} "
        f"-> {args.onnx}"
    )


if __name__ == "__main__":
    main()

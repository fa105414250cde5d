"""DVC stage `train_detbox`: the camera-aware decision CNN trained with a share of every epoch drawn
from the detector's own (cross-fitted) boxes (refineany3d.experiments.detbox; issue 12, item 2) ->
models/decision_det/, models/decision_det.onnx, metrics/detbox.json.

    python -m stages.train_detbox [--params params.yaml] --samples data/samples.parquet --crops data/crops \
        --detbox data/detbox --model models/decision_det --onnx models/decision_det.onnx \
        --metrics metrics/detbox.json [--twin models/decision_cam/run.json]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.detbox import train_detbox


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--detbox", type=Path, required=True)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--onnx", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--twin", type=Path, help="the camera-aware twin's run.json, compared on the same val objects")
    args = ap.parse_args()
    r = train_detbox(
        Params.from_yaml(args.params),
        args.samples,
        args.crops,
        args.detbox,
        args.model,
        args.onnx,
        args.metrics,
        args.twin,
    )
    b, ch = r["train"]["best"], r["val_change"]
    vs = f" ({ch['DirAcc']:+.1f} / {ch['FullAcc']:+.1f} vs the camera-aware twin)" if ch else ""
    print(
        f"train_detbox: best epoch {b['epoch']}: val DirAcc {b['DirAcc']:.1f} FullAcc {b['FullAcc']:.1f}{vs} "
        f"-> {args.onnx}"
    )


if __name__ == "__main__":
    main()

"""DVC stage `train_scenecnn`: the detector-box decision CNN with scene inputs (the scene fusion's
opinions beside the camera context; refineany3d.experiments.scenecnn; issue 12, item 4) ->
models/decision_scene/, models/decision_scene.onnx (the fusion calibration in its metadata),
metrics/scenecnn.json.

    python -m stages.train_scenecnn [--params params.yaml] --samples data/samples.parquet --crops data/crops \
        --scene data/scenecnn --detbox data/detbox --fusion models/fusion.json --model models/decision_scene \
        --onnx models/decision_scene.onnx --metrics metrics/scenecnn.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.scenecnn import train_scenecnn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--scene", type=Path, required=True)
    ap.add_argument("--detbox", type=Path, required=True, help="the detector-box folder whose crops/ the rows use")
    ap.add_argument("--fusion", type=Path, required=True)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--onnx", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    r = train_scenecnn(
        Params.from_yaml(args.params),
        args.samples,
        args.crops,
        args.scene,
        args.detbox / "crops",
        args.fusion,
        args.model,
        args.onnx,
        args.metrics,
    )
    b = r["train"]["best"]
    print(
        f"train_scenecnn: best epoch {b['epoch']}: val DirAcc {b['DirAcc']:.1f} FullAcc {b['FullAcc']:.1f} "
        f"-> {args.onnx}"
    )


if __name__ == "__main__":
    main()

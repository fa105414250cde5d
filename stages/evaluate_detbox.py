"""DVC stage `evaluate_detbox`: the detector-box-trained decision CNN (stage train_detbox) scored
alone with the closed-set and Refine3D protocols (refineany3d.experiments.detbox_eval; issue 12) ->
data/detbox_eval/ (the runs' full records, gallery), metrics/detbox_eval.json.

    python -m stages.evaluate_detbox [--params params.yaml] --model models/decision_det.onnx \
        --detections data/detections --out data/detbox_eval --metrics metrics/detbox_eval.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.detbox_eval import evaluate_detbox
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", required=True)
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    r = evaluate_detbox(Params.from_yaml(args.params), args.model, args.detections, args.out)
    atomic_write_json(args.metrics, r, indent=1)
    cs, ci = r["closed_set"], r["closed_set"]["delta_ci"]["overall"]
    std = r["refine3d"]["splits"].get("standard", {})
    print(
        f"evaluate_detbox: {cs['backend']}: AP3D {cs['before']['AP3D']} {cs['delta']['AP3D']:+.2f} "
        f"[{ci['lo']:+.2f}, {ci['hi']:+.2f}]; Refine3D standard DirAcc {std.get('DirAcc')} FullAcc "
        f"{std.get('FullAcc')} -> {args.metrics}"
    )


if __name__ == "__main__":
    main()

"""DVC stage `detect`: train the small monocular 3D detector on the GT training labels and write
its predictions (Omni3D results JSON, one file per dataset file; GT 2D boxes = the paper's
"w/ GT 2D box" setting, or detector.boxes2d = a 2D detections file) -> models/detector/,
data/detections/<Name>_<split>.json, metrics/detector.json.

    python -m stages.detect [--params params.yaml] --model models/detector --out data/detections
        --metrics metrics/detector.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.predict import train_and_predict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    r = train_and_predict(Params.from_yaml(args.params).detector, args.model, args.out, args.metrics)
    v = r["final_val"] or {}
    print(
        f"detect: trained on {r['train']['objects']} GT objects ({r['train']['rejects']} left out) in "
        f"{r['train_seconds']:.0f} s; val median depth error {v.get('depth_rel_err_median')}, yaw error "
        f"{v.get('yaw_err_deg_median')} deg; {r['predictions']['predictions']} predictions "
        f"({r['predictions']['skipped']} 2D boxes skipped) -> {args.out}"
    )


if __name__ == "__main__":
    main()

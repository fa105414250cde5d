"""DVC stage `refine`: the iterative loop over the pipeline's predictions (refineany3d.refine.files):
the detector's test predictions (refine.model), the train and test auto-labels
(autolabel.refine_backend; `retrain` trains on them, `evaluate` scores them) and the real KITTI
LiDAR boxes (refine.kitti_backends, the do-no-harm check) -> data/refined/, metrics/refine.json.

    python -m stages.refine [--params params.yaml] --detections data/detections --autolabels data/autolabels
        --kitti data/kitti --out data/refined --metrics metrics/refine.json --pictures plots/refine_kitti
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.refine.files import refine_stage, write_summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--autolabels", type=Path, required=True)
    ap.add_argument("--kitti", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--pictures", type=Path, required=True, help="before / after pictures of the KITTI frames")
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    test, train = expand_globs(p.experiments.test), expand_globs(p.detector.train)
    s = refine_stage(p, test, train, args.detections, args.autolabels, args.kitti, args.out, args.pictures)
    write_summary(s, args.metrics)
    moved = {g: sum(v["moved"] for v in s[g].values()) for g in ("detections", "autolabels")}
    rows = [(name, b) for name, row in s["kitti"].items() for b in row.values()]
    ok = "; ".join(f"{name} [{b['backend']}] {b['first_ok_pct']}% <depth_ok>" for name, b in rows)
    print(
        f"refine: {moved['detections']} detector boxes and {moved['autolabels']} auto-labels moved; "
        f"KITTI LiDAR boxes, first call: {ok or 'none'} -> {args.out}, {args.metrics}"
    )


if __name__ == "__main__":
    main()

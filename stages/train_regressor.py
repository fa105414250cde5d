"""DVC stage `train_regressor`: the scene regressor (refineany3d.experiments.scene_regressor),
trained on the cross-fitted detector boxes of the train split (stage crossfit), ridge / shrink /
margin chosen on the detector's VAL predictions -> models/scene_regressor.json,
metrics/scene_regressor.json. The backend "regressor:models/scene_regressor.json" uses it.

    python -m stages.train_regressor [--params params.yaml] --crossfit data/crossfit --detections data/detections \
        --fusion models/fusion.json --out models/scene_regressor.json --metrics metrics/scene_regressor.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.scene_regressor import train_regressor
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--crossfit", type=Path, required=True)
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--fusion", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    s = p.scene
    model, record = train_regressor(
        expand_globs(p.detector.train),
        expand_globs(p.detector.val),
        p.detector.image_root,
        args.crossfit,
        args.detections,
        args.fusion,
        p.experiments.groups,
        s.ridges,
        s.shrinks,
        s.margins,
        s.n_boot,
        s.seed,
    )
    atomic_write_json(args.out, model.to_json(), indent=1)
    atomic_write_json(args.metrics, record, indent=1)
    chosen = "; ".join(
        f"{k}: shrink {v['shrink']}, margin {'never' if v.get('never_move') else v['margin']}"
        for k, v in record["selection"]["chosen"].items()
    )
    print(
        f"train_regressor: val AP3D {record['val_AP3D_detector']['AP3D']} -> {record['val_AP3D_regressor']['AP3D']} "
        f"({chosen}; {record['selection']['configurations_tried']} configurations) -> {args.out}"
    )


if __name__ == "__main__":
    main()

"""DVC stage `train_gain_head`: the per-action IoU-gain head (refineany3d.experiments.gain_head),
trained on the cross-fitted detector boxes of the train split (stage crossfit) and their
action-moved copies, margins chosen on the detector's VAL predictions; one model per seed ->
models/gain_head/seed<s>.json (and, with gain_head.plans, plans_seed<s>.json: the head that also
scores the scene plans), metrics/gain_head.json. The backend "gainhead:models/gain_head/seed0.json"
uses one.

    python -m stages.train_gain_head [--params params.yaml] --crossfit data/crossfit --detections data/detections \
        --fusion models/fusion.json --out models/gain_head --metrics metrics/gain_head.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.gain_head import train_gain_heads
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
    models, record = train_gain_heads(
        expand_globs(p.detector.train),
        expand_globs(p.detector.val),
        p.detector.image_root,
        args.crossfit,
        args.detections,
        args.fusion,
        p.gain_head,
        p.experiments.groups,
        p.experiments.t_max,
        p.experiments.chunk,
        p.scene.n_boot,
    )
    for stem, model in models.items():
        atomic_write_json(args.out / f"{stem}.json", model.to_json(), indent=1)
    atomic_write_json(args.metrics, record, indent=1)
    runs = [("seed", r) for r in record["seeds"].items()] + [
        ("plans seed", r) for r in record.get("plans_seeds", {}).items()
    ]
    per_seed = "; ".join(f"{kind} {s}: {r['val_AP3D_gain_head']['AP3D']}" for kind, (s, r) in runs)
    print(
        f"train_gain_head: val AP3D {record['val_AP3D_detector']['AP3D']} -> {per_seed} "
        f"({record['configurations_tried']} configurations) -> {args.out}"
    )


if __name__ == "__main__":
    main()

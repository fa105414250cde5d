"""Stage train_visual_head: the IoU-gain head that reads the scene AND the decision CNN's view of the
crop (refineany3d.experiments.visual_head), trained on cross-fitted detector boxes and perturbed-GT
slot samples, margins chosen on val -> models/visual_head/seed<s>.json (with visual_head.plans also
plans_seed<s>.json, the head that scores the scene plans too), metrics/visual_head.json.

    python -m stages.train_visual_head [--params params.yaml] --crossfit data/crossfit --detections data/detections \
        --fusion models/fusion.json --out models/visual_head --metrics metrics/visual_head.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.visual_head import train_visual_heads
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
    models, record = train_visual_heads(
        p, expand_globs(p.detector.train), expand_globs(p.detector.val), args.crossfit, args.detections, args.fusion
    )
    for stem, model in models.items():
        atomic_write_json(args.out / f"{stem}.json", model.to_json(), indent=1)
    atomic_write_json(args.metrics, record, indent=1)
    per_seed = "; ".join(
        f"{kind}seed {s}: {r['val_AP3D_visual_head']['AP3D']}"
        for kind, seeds in (("", record["seeds"]), ("plans_", record.get("plans_seeds", {})))
        for s, r in seeds.items()
    )
    print(
        f"train_visual_head: val AP3D {record['val_AP3D_detector']['AP3D']} -> {per_seed} "
        f"({record['configurations_tried']} configurations, {record['seconds']} s) -> {args.out}"
    )


if __name__ == "__main__":
    main()

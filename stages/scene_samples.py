"""DVC stage `scene_samples`: the detector-box samples (stage detbox_samples) with each state's scene
inputs, the scene fusion's ground and detector opinions of its object computed from the cross-fitted
boxes of its image under the val-fitted fusion calibration (refineany3d.experiments.scenecnn; issue 12,
item 4) -> data/scenecnn/samples.parquet, metrics/scene_samples.json.

    python -m stages.scene_samples [--params params.yaml] --crossfit data/crossfit --detbox data/detbox \
        --fusion models/fusion.json --out data/scenecnn --metrics metrics/scene_samples.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.scenecnn import build_scene_samples
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--crossfit", type=Path, required=True)
    ap.add_argument("--detbox", type=Path, required=True)
    ap.add_argument("--fusion", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    s = build_scene_samples(
        expand_globs(p.detector.train), Path(p.detector.image_root), args.crossfit, args.detbox, args.fusion, args.out
    )
    atomic_write_json(args.metrics, s, indent=1)
    print(
        f"scene_samples: {s['rows']} samples, {100 * s['scene_available']:.1f} % with a scene; the fusion points the "
        f"label's way for {s['fused_direction_agrees_with_label']} % of moving detector states -> {args.out}"
    )


if __name__ == "__main__":
    main()

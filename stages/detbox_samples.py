"""DVC stage `detbox_samples`: the cross-fitted detector boxes of the train split (stage crossfit) and
their action-moved copies as decision-model samples, each labelled with its best-IoU action, crops cut
as at inference (refineany3d.experiments.detbox; issue 12, item 2) -> data/detbox/{samples,rejects}.parquet,
data/detbox/crops/, metrics/detbox_samples.json.

    python -m stages.detbox_samples [--params params.yaml] --crossfit data/crossfit --out data/detbox \
        --metrics metrics/detbox_samples.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.detbox import build_detbox_samples
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--crossfit", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    s = build_detbox_samples(
        expand_globs(p.detector.train),
        Path(p.detector.image_root),
        args.crossfit,
        p.perturb.crop,
        p.detbox,
        args.out,
        p.perturb.jpeg_quality,
    )
    atomic_write_json(args.metrics, s, indent=1)
    print(
        f"detbox_samples: {s['predictions']} predictions = {s['objects']} objects kept + {s['rejected']} rejected "
        f"-> {s['rows']} samples in {args.out}"
    )


if __name__ == "__main__":
    main()

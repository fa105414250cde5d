"""DVC stage `ceilings`: what AP3D depth-only refinement of the detector's boxes could reach
(refineany3d.experiments.ceilings): GT depth on the box's ray, a perfect visual judge, the
judge's move shrunk by the val-optimal w, the scene fusion with a fitted and an oracle plane,
and the detector's error structure, on val and test -> metrics/ceilings.json.

    python -m stages.ceilings [--params params.yaml] --detections data/detections \
        --fusion models/fusion.json --metrics metrics/ceilings.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.ceilings import run_ceilings
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--fusion", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    r = run_ceilings(
        expand_globs(p.detector.val),
        expand_globs(p.experiments.test),
        p.detector.image_root,
        args.detections,
        p.experiments.groups,
        args.fusion,
    )
    atomic_write_json(args.metrics, r, indent=1)
    rows = ", ".join(f"{k} {v['AP3D']}" for k, v in r["test"]["rows"].items())
    print(f"ceilings (test AP3D): {rows}; w = {r['test']['w']} -> {args.metrics}")


if __name__ == "__main__":
    main()

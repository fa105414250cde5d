"""DVC stage `evaluate_heldout`: the held-out real check (nuScenes frames, never tuned on), scored
once with the Refine3D protocol -> data/heldout/nuscenes.json, metrics/heldout.json
(refineany3d.experiments.heldout).

    python -m stages.evaluate_heldout [--params params.yaml] --out data/heldout/nuscenes.json \
        --metrics metrics/heldout.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.heldout import run_heldout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    res = run_heldout(Params.from_yaml(args.params), args.out, args.metrics)
    rows = res["rows"]["nuscenes"]
    best = max(rows, key=lambda k: rows[k]["DirAcc"])
    print(
        f"evaluate_heldout: nuScenes {res['accounting']['objects']} objects, {len(rows)} backends, best DirAcc "
        f"{rows[best]['DirAcc']:.1f} ({best}) -> {args.metrics}"
    )


if __name__ == "__main__":
    main()

"""DVC stage `viz_kitti`: wireframe PNGs of every converted KITTI root (GT solid, predictions dashed).

python -m stages.viz_kitti [--params params.yaml] --data data/kitti --out plots/kitti
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.io import load_omni3d, load_results
from refineany3d.viz import visualize_dataset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    params = Params.from_yaml(args.params)
    n = 0
    for name, root in params.kitti.roots.items():
        ds = load_omni3d(args.data / f"{name}.json", image_root=root)
        pred_path = args.data / f"{name}_pred.json"
        preds = load_results(pred_path)[0] if name in params.kitti.results else None
        n += len(
            visualize_dataset(ds, root, args.out / name, preds, params.viz.min_score, params.viz.max_images or None)
        )
    print(f"viz_kitti: {n} pictures -> {args.out}")


if __name__ == "__main__":
    main()

"""DVC stage `convert_kitti`: each real KITTI folder in params `kitti.roots` -> data/kitti/<name>.json,
each fixed part of `kitti.partitions` -> data/kitti/<name>_<part>.json (the frames whose id lies in
[first, last]), and each KITTI result folder in `kitti.results` -> data/kitti/<name>_pred.json.

    python -m stages.convert_kitti [--params params.yaml] --out data/kitti
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.io import kitti_results_dir_to_predictions, kitti_root_to_omni3d, save_omni3d, save_results
from refineany3d.io.convert import frame_subset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).kitti
    n_img = n_ann = n_pred = n_other = 0
    for name, root in cfg.roots.items():
        ds = kitti_root_to_omni3d(root, cfg.split, cfg.cam_offset, name=name)
        save_omni3d(ds, args.out / f"{name}.json")
        n_img, n_ann = n_img + len(ds.images), n_ann + len(ds.annotations)
        for part, (first, last) in cfg.partitions.get(name, {}).items():
            sub = frame_subset(ds, str(first), str(last), part)
            save_omni3d(sub, args.out / f"{name}_{part}.json")
            print(
                f"convert_kitti: {name}_{part}: frames {first}-{last}, {len(sub.images)} images, "
                f"{len(sub.annotations)} annotations"
            )
        if name in cfg.results:
            preds, other = kitti_results_dir_to_predictions(cfg.results[name], ds, only_dataset_frames=True)
            save_results(preds, args.out / f"{name}_pred.json")
            n_pred, n_other = n_pred + len(preds), n_other + len(other)
    print(
        f"convert_kitti: {len(cfg.roots)} roots, {n_img} images, {n_ann} annotations, {n_pred} predictions "
        f"({n_other} result files matched no frame of their root) -> {args.out}"
    )


if __name__ == "__main__":
    main()

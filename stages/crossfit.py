"""DVC stage `crossfit`: cross-fitted detector predictions on the TRAIN split
(refineany3d.detector.crossfit): K detectors (params detector, K = scene.crossfit_folds), each
trained on K - 1 folds of the train images and predicting the fold it never saw, so every train
object gets a realistic detector box -> data/crossfit/<Name>_train.json, metrics/crossfit.json.

    python -m stages.crossfit [--params params.yaml] --out data/crossfit --metrics metrics/crossfit.json
    python -m stages.crossfit --seed 1 --out data/crossfit_seed1 --metrics metrics/crossfit_seed1.json

`--seed` (default scene.crossfit_seed) draws another fold assignment and other detector seeds:
stage crossfit_seed1, the protocol's second cross-fitting seed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.crossfit import crossfit_predictions
from refineany3d.detector.train import expand_globs
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--seed", type=int, help="cross-fitting seed (default: params scene.crossfit_seed)")
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    seed = p.scene.crossfit_seed if args.seed is None else args.seed
    r = crossfit_predictions(
        p.detector,
        expand_globs(p.detector.train),
        p.detector.image_root,
        p.scene.crossfit_folds,
        seed,
        args.out,
    )
    atomic_write_json(args.metrics, r, indent=1)
    print(
        f"crossfit: {r['folds']} fold detectors, {sum(r['predictions'].values())} train predictions in "
        f"{r['seconds']:.0f} s -> {args.out}"
    )


if __name__ == "__main__":
    main()

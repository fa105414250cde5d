"""DVC stage `calibrate_fusion`: the scene-fusion refiner's calibration (refineany3d.experiments.
scene_fusion): ground priors from the TRAIN split's GT, sds / biases / shrink / margin from the
detector's VAL predictions (never the test split) -> models/fusion.json, metrics/fusion.json.
The backend "fusion:models/fusion.json" uses it.

    python -m stages.calibrate_fusion [--params params.yaml] --detections data/detections \
        --out models/fusion.json --metrics metrics/fusion.json [--results-suffix ""]

The stage `calibrate_fusion_autolabel` runs it on the auto-labeler's val labels
(--detections data/autolabels --results-suffix _results -> models/fusion_autolabel.json): the
auto-labels' errors (a per-image depth scale) are not the detector's, so they get their own
calibration.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.scene_fusion import calibrate_fusion
from refineany3d.io.atomic import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument(
        "--results-suffix", default="", help="boxes file = <val stem><suffix>.json ('_results': auto-labels)"
    )
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    s = p.scene
    model, record = calibrate_fusion(
        expand_globs(p.detector.val),
        expand_globs(p.detector.train),
        p.detector.image_root,
        args.detections,
        p.experiments.groups,
        s.priors,
        s.shrinks,
        s.margins,
        s.n_boot,
        s.seed,
        s.default or None,
        args.results_suffix,
    )
    atomic_write_json(args.out, model.to_json(), indent=1)
    atomic_write_json(args.metrics, record, indent=1)
    chosen = "; ".join(
        f"{k}: shrink {v['shrink']}, margin {'never' if v.get('never_move') else v['margin']}"
        for k, v in record["selection"]["chosen"].items()
    )
    print(
        f"calibrate_fusion: val AP3D {record['val_AP3D_detector']['AP3D']} -> {record['val_AP3D_fusion']['AP3D']} "
        f"({chosen}; {record['selection']['configurations_tried']} configurations) -> {args.out}"
    )


if __name__ == "__main__":
    main()

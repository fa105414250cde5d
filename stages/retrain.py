"""DVC stage `retrain`: refine the auto-labels of the training files (autolabel.refine_backend),
then train the detector recipe (params `detector`) on the auto-labels and on the refined ones
and predict the test files -> data/retrain/{autolabels_refined, detections_autolabel,
detections_refined}/, models/retrain/detector_{autolabel,refined}/, data/retrain/retrain.json.

    python -m stages.retrain [--params params.yaml] [--autolabels data/autolabels] [--out data/retrain]
        [--models models/retrain]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.retrain import retrain
from refineany3d.detector.train import expand_globs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--autolabels", type=Path, default=Path("data/autolabels"))
    ap.add_argument("--out", type=Path, default=Path("data/retrain"))
    ap.add_argument("--models", type=Path, default=Path("models/retrain"))
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    s = retrain(p.detector, p.autolabel.refine_backend, args.autolabels, expand_globs(p.experiments.test),
                p.detector.image_root, args.out, p.experiments.t_max, model_root=args.models)
    moved = sum(v["moved"] for v in s["refine_labels"].values())
    print(f"retrain: refined the auto-labels with {s['backend']} ({moved} moved); detectors trained on "
          f"{s['autolabel']['train']['objects']} auto-labels and {s['refined']['train']['objects']} refined "
          f"auto-labels -> {args.models}; test predictions -> {args.out}")

if __name__ == "__main__":
    main()

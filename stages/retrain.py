"""DVC stage `retrain`: refine the auto-labels of the training files (autolabel.refine_backend),
then, for each seed of autolabel.retrain_seeds, train the detector recipe (params `detector`) on
the auto-labels and on the refined ones and predict the test files -> data/retrain/autolabels_refined/,
data/retrain/seed<s>/detections_{autolabel,refined}/, models/retrain/seed<s>/detector_{autolabel,refined}/,
data/retrain/retrain.json.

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
    s = retrain(
        p.detector,
        p.autolabel.refine_backend,
        args.autolabels,
        expand_globs(p.experiments.test),
        p.detector.image_root,
        args.out,
        p.experiments.t_max,
        model_root=args.models,
        seeds=p.autolabel.retrain_seeds,
    )
    moved = sum(v["moved"] for v in s["refine_labels"].values())
    first = s[f"seed{s['seeds'][0]}"]
    print(
        f"retrain: refined the auto-labels with {s['backend']} ({moved} moved); detectors trained on "
        f"{first['autolabel']['train']['objects']} auto-labels and {first['refined']['train']['objects']} refined "
        f"auto-labels, seeds {s['seeds']} -> {args.models}; test predictions -> {args.out}"
    )


if __name__ == "__main__":
    main()

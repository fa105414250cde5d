"""DVC stage `retrain`: for each seed of autolabel.retrain_seeds, train the detector recipe (params
`detector`) on the auto-labels (stage autolabel) and on the refined ones (stage refine) and predict
the test files -> data/retrain/seed<s>/detections_{autolabel,refined}/,
models/retrain/seed<s>/detector_{autolabel,refined}/, data/retrain/retrain.json.

    python -m stages.retrain [--params params.yaml] --autolabels data/autolabels
        --refined data/refined/autolabels --out data/retrain --models models/retrain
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
    ap.add_argument("--autolabels", type=Path, required=True)
    ap.add_argument("--refined", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--models", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    s = retrain(
        p.detector,
        args.autolabels,
        args.refined,
        expand_globs(p.experiments.test),
        p.detector.image_root,
        args.out,
        model_root=args.models,
        seeds=p.autolabel.retrain_seeds,
    )
    first = s[f"seed{s['seeds'][0]}"]
    print(
        f"retrain: detectors trained on {first['autolabel']['train']['objects']} auto-labels and "
        f"{first['refined']['train']['objects']} refined auto-labels ({args.refined}), seeds {s['seeds']} "
        f"-> {args.models}; test predictions -> {args.out}"
    )


if __name__ == "__main__":
    main()

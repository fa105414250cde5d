"""DVC stage `autolabel`: lift every GT 2D box of the autolabel.inputs files to a 3D pseudo-label
with a depth map (the synthetic depth degraded like a depth foundation model, or depth model
outputs from files; docs/custom_data.md) -> data/autolabels/<Name>_<split>.json (dataset JSON,
training labels), <Name>_<split>_results.json (results JSON), summary.json; metrics/autolabel_labels.json.

    python -m stages.autolabel [--params params.yaml] --out data/autolabels --metrics metrics/autolabel_labels.json
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from refineany3d.autolabel.run import autolabel_files
from refineany3d.config import Params
from refineany3d.detector.train import expand_globs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).autolabel
    s = autolabel_files(
        cfg,
        expand_globs(cfg.inputs),
        [] if cfg.priors_file else expand_globs(cfg.priors_from),
        cfg.image_root,
        args.out,
    )
    args.metrics.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.out / "summary.json", args.metrics)
    q = {k: v["quality"]["depth_rel_err_median"] for k, v in s["files"].items()}
    print(
        f"autolabel: {s['labels']} pseudo-labels, {s['rejects']} 2D boxes not lifted (reasons in summary.json); "
        f"median |z - z*| / z* per file {q} -> {args.out}"
    )


if __name__ == "__main__":
    main()

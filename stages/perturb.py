"""DVC stage `perturb`: kept annotations (data/judged.parquet, or any table with the
annotations.parquet columns) -> one crop per annotation (data/crops/<shard>/<ann_id>.jpg), 9
depth-perturbation samples per annotation (data/samples.parquet), the perturb rejects
(data/rejects_perturb.parquet), the action-token distribution (metrics/perturb_distribution.json)
and a contact sheet (plots/perturb_examples.png). Finished shards are skipped on rerun.

    python -m stages.perturb [--params params.yaml] --input data/judged.parquet --crops data/crops
        --out data/samples.parquet --rejects data/rejects_perturb.parquet
        --metrics metrics/perturb_distribution.json --plot plots/perturb_examples.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.curation.perturb import run_perturb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--input", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--rejects", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--plot", type=Path, required=True)
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).perturb
    m = run_perturb(args.input, args.crops, args.out, args.rejects, args.metrics, args.plot, cfg)
    print(
        f"perturb: {m['n_annotations_in']} annotations -> {m['n_samples']} samples "
        f"({m['n_sample_rejects']} sample rejects, {m['n_annotation_rejects']} annotation rejects, "
        f"{m['resampled_samples']} re-sampled) in {m['n_shards']} shards ({m['shards_skipped']} resumed) -> {args.out}"
    )


if __name__ == "__main__":
    main()

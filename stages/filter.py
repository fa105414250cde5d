"""DVC stage `filter`: the Omni3D dataset JSONs matched by params `filter.inputs` -> the kept
annotations (data/annotations.parquet), every other record with its first failing rule
(data/rejects.parquet), and the per-dataset retention table (metrics/retention_geometric.json,
with .md and .csv renderings beside it).

    python -m stages.filter [--params params.yaml] --out data/annotations.parquet
                            --rejects data/rejects.parquet --metrics metrics/retention_geometric.json

`--sources real_training` filters the datasets of params `real_training.sources` instead (each
JSON with its own image root; the thresholds stay `filter.*`): stage `filter_real`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.curation.filter import run_filter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--rejects", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument(
        "--sources",
        choices=["filter", "real_training"],
        default="filter",
        help="params section whose datasets are filtered (filter.inputs, or real_training.sources)",
    )
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    sources = p.real_training.sources if args.sources == "real_training" else None
    res = run_filter(p.filter, args.out, args.rejects, args.metrics, sources=sources)
    tot = res.retention["total"]
    print(
        f"filter: {len(res.retention['inputs'])} files, {tot['raw']} annotations -> {tot['after_geometric']} kept "
        f"({tot['pct']:.1f}%), {res.rejects.num_rows} rejects "
        f"({res.retention['images_rejected_by_reader']} image records) -> {args.out}, {args.rejects}"
    )


if __name__ == "__main__":
    main()

"""DVC stage `filter`: the Omni3D dataset JSONs matched by params `filter.inputs` -> the kept
annotations (data/annotations.parquet), every other record with its first failing rule
(data/rejects.parquet), and the per-dataset retention table (metrics/retention_geometric.json,
with .md and .csv renderings beside it).

    python -m stages.filter [--params params.yaml] --out data/annotations.parquet
                            --rejects data/rejects.parquet --metrics metrics/retention_geometric.json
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
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).filter
    res = run_filter(cfg, args.out, args.rejects, args.metrics)
    tot = res.retention["total"]
    print(
        f"filter: {len(res.retention['inputs'])} files, {tot['raw']} annotations -> {tot['after_geometric']} kept "
        f"({tot['pct']:.1f}%), {res.rejects.num_rows} rejects "
        f"({res.retention['images_rejected_by_reader']} image records) -> {args.out}, {args.rejects}"
    )


if __name__ == "__main__":
    main()

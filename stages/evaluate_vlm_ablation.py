"""DVC stage `evaluate_vlm_ablation`: the paper's ablation table at tiny scale (refineany3d.
experiments.vlm_ablation): every row of vlm_ablation.rows, once per seed, trained through stage 1 +
stage 2 on the fixed budget and scored on the same val samples -> metrics/vlm_ablation.json.

    python -m stages.evaluate_vlm_ablation --params params.yaml --samples data/samples.parquet \
        --cot data/cot.parquet --crops data/crops --metrics metrics/vlm_ablation.json
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.vlm_ablation import run_ablation
from refineany3d.io.atomic import atomic_write_json


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--cot", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    p = Params.from_yaml(args.params)
    with tempfile.TemporaryDirectory(prefix="vlm_ablation_") as work:  # the row models are not kept
        record = run_ablation(p.vlm, p.vlm_ablation, args.samples, args.cot, args.crops, work)
    atomic_write_json(args.metrics, record, indent=1)
    rows = "; ".join(f"{k} {v['DirAcc']}/{v['FullAcc']}" for k, v in record["rows"].items())
    held = sum(o["holds_every_seed"] for o in record["orderings"])
    print(
        f"evaluate_vlm_ablation: DirAcc/FullAcc {rows}; {held} of {len(record['orderings'])} of the paper's "
        f"orderings hold on every seed -> {args.metrics}"
    )


if __name__ == "__main__":
    main()

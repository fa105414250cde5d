"""DVC stage `train_stage1`: action-token warm-up of the VLM (only the new token rows train).

    python -m stages.train_stage1 --params params.yaml --samples data/samples.parquet --cot data/cot.parquet \
        --crops data/crops --out models/stage1 --metrics metrics/vlm_stage1.json
    torchrun --nproc_per_node N -m stages.train_stage1 ...          (same arguments, DDP)

With `vlm.model: tiny` the tiny random Qwen3-VL is built first (its results are labelled
"tiny random-init Qwen3-VL trained on CPU — not the paper's model"). See refineany3d.vlm.train.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from refineany3d.config import Params
from refineany3d.vlm.pipeline import run_train_stage


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--cot", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, default=None)
    ap.add_argument("--keep-state", action="store_true", help="keep the resumable state in <out>.work/")
    args = ap.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    cfg = Params.from_yaml(args.params).vlm
    run_train_stage(
        1, cfg, args.samples, args.cot, args.crops, args.out, metrics=args.metrics, keep_state=args.keep_state
    )


if __name__ == "__main__":
    main()

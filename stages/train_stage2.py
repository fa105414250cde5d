"""DVC stage `train_stage2`: joint fine-tuning of the VLM (LLM + token rows; vision tower frozen),
then DirAcc / FullAcc / ms per object on the val split with and without the CoT.

    python -m stages.train_stage2 --params params.yaml --samples data/samples.parquet --cot data/cot.parquet \
        --crops data/crops --init models/stage1 --out models/stage2 --metrics metrics/vlm_stage2.json
    python -m stages.train_stage2 ... --variant cot --out models/stage2_cot   (the recipe's CoT twin: cot_share 1)
    torchrun --nproc_per_node 8 -m stages.train_stage2 ...                                    (DDP)
    accelerate launch --config_file configs/accelerate_zero3.yaml -m stages.train_stage2 ...   (ZeRO-3)

See refineany3d.vlm.train and docs/scaling.md.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from refineany3d.config import Params
from refineany3d.vlm.pipeline import VARIANTS, run_train_stage


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--cot", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--init", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, default=None)
    ap.add_argument(
        "--variant", choices=sorted(VARIANTS), default="recipe", help="cot = the recipe's CoT twin (cot_share 1)"
    )
    ap.add_argument("--keep-state", action="store_true", help="keep the resumable state in <out>.work/")
    args = ap.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    cfg = VARIANTS[args.variant](Params.from_yaml(args.params).vlm)
    run_train_stage(
        2,
        cfg,
        args.samples,
        args.cot,
        args.crops,
        args.out,
        init=args.init,
        metrics=args.metrics,
        keep_state=args.keep_state,
    )


if __name__ == "__main__":
    main()

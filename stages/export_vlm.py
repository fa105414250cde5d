"""DVC stage `export_vlm`: the servable refiner folder (HF weights + tokenizer + processor +
generation config + action_tokens.json contract) from the stage-2 model.

    python -m stages.export_vlm --params params.yaml --model models/stage2 --out models/refiner \
        --metrics metrics/vlm_export.json
    python -m stages.export_vlm ... --variant cot --model models/stage2_cot --out models/refiner_cot   (the CoT twin)

T_max in the contract is the refinement loop's `refine.t_max`. Serve it with
`vllm serve models/refiner --served-model-name refiner`. See refineany3d.vlm.export.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from refineany3d.config import Params
from refineany3d.vlm.pipeline import VARIANTS, run_export


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, default=None)
    ap.add_argument(
        "--variant", choices=sorted(VARIANTS), default="recipe", help="cot = the recipe's CoT twin (cot_share 1)"
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    params = Params.from_yaml(args.params)
    run_export(VARIANTS[args.variant](params.vlm), args.model, args.out, params.refine.t_max, metrics=args.metrics)


if __name__ == "__main__":
    main()

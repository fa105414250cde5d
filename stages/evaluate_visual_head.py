"""DVC stage `evaluate_visual_head`: the visual IoU-gain heads (stages train_visual_head, _cf1: two
cross-fittings x the model seeds) scored with the closed-set protocol (every model, one run) and
Refine3D (the first of each kind: steps only, and with visual_head.plans the plan head too)
(refineany3d.experiments.visual_head) ->
data/visual_head_eval/ (the runs' records, gallery), metrics/visual_head_eval.json.

    python -m stages.evaluate_visual_head [--params params.yaml] --model-dir models/visual_head models/visual_head_cf1 \
        --detections data/detections --out data/visual_head_eval --metrics metrics/visual_head_eval.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.experiments.visual_head import evaluate_visual_heads
from refineany3d.io.atomic import atomic_write_json


def standard_cell(table: dict) -> str:
    """'DirAcc / FullAcc' of one Refine3D table's standard split."""
    std = table["splits"].get("standard", {})
    return f"{std.get('DirAcc')} / {std.get('FullAcc')}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument(
        "--model-dir",
        type=Path,
        nargs="+",
        required=True,
        help="folders of seed<s>.json (stage train_visual_head[_cf1])",
    )
    ap.add_argument("--detections", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    kinds = ["seed"] + (["plans_seed"] if p.visual_head.plans else [])
    models = [f"vgainhead:{d / f'{k}{s}.json'}" for k in kinds for d in args.model_dir for s in p.visual_head.seeds]
    r = evaluate_visual_heads(p, models, args.detections, args.out)
    atomic_write_json(args.metrics, r, indent=1)
    cells = "; ".join(f"{s.rsplit('/', 1)[-1]} {row['delta']['AP3D']:+.2f}" for s, row in r["closed_set"].items())
    tables = [r["refine3d"], *([r["refine3d_plans"]] if r.get("refine3d_plans") else [])]
    std = "; ".join(f"{t['backend']} {standard_cell(t)}" for t in tables)
    print(f"evaluate_visual_head: closed-set dAP3D {cells}; Refine3D standard DirAcc / FullAcc {std} -> {args.metrics}")


if __name__ == "__main__":
    main()

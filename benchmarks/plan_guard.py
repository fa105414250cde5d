"""The plan head's range guard on VAL (docs/refinement.md, "A defect of the plan head"): for each
plan-head model and each guard, the val AP3D of the detector's refined boxes and, on a
Refine3D-style probe built from the val JSONs (every category, novel ones included; perturbed GT,
scene rounds), how many samples end more than 2x too far / under 0.5x too near, the worst ratio of
final to GT depth and the mean relative depth error. One JSON line per (model, guard).

    .venv/bin/python benchmarks/plan_guard.py [MODEL.json ...] [--params params.yaml] [--guards none 6 4]
        (default models: models/gain_head*/plans_seed*.json)

Guard `none` offers every plan; a number z offers a plan only to a box whose every standardised
input lies within z sd of the head's training mean (DatasetGainHead.plan_range; committed: Z_CLIP = 6). Reads
the detector's val predictions (stage detect) and the val JSONs (stage data); never the test split.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.experiments.closed_set import load_predictions
from refineany3d.experiments.common import TestSet, ap3d, refine_all, refined_predictions
from refineany3d.experiments.refine3d import build_test_set, refine_in_scenes
from refineany3d.refine.backends import make_decider


def set_guard(decider, guard: str) -> None:
    """Set every sub-dataset head's plan range to the guard's (`none`: plans offered to every box)."""
    for head in decider.model.datasets.values():
        head.plan_range = np.inf if guard == "none" else float(guard)


def probe_errors(probe, decider, p: Params) -> dict:
    """Final / GT depth on the probe: counts beyond 2x either way, the worst ratio, mean |rel err|."""
    gt = np.array([probe.objects[s.obj].gt.depth for s in probe.samples])  # (S,)
    res = refine_in_scenes(probe, decider, p.refine3d.t_max, p.refine3d.scene_score, p.refine3d.seed, False)
    ratio = np.array([r.box.depth for r in res]) / gt  # (S,)
    return {
        "n": len(ratio),
        "over_2x": int((ratio > 2).sum()),
        "under_half": int((ratio < 0.5).sum()),
        "worst_ratio": round(float(max(ratio.max(), 1 / ratio.min())), 2),
        "mean_abs_rel_err": round(float(np.abs(ratio - 1).mean()), 4),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--detections", type=Path, default=Path("data/detections"))
    ap.add_argument("--guards", nargs="+", default=["none", "6", "4"])
    ap.add_argument("models", nargs="*")
    a = ap.parse_args(argv)
    p = Params.from_yaml(a.params)
    cfg = p.experiments
    models = a.models or sorted(str(m) for m in Path("models").glob("gain_head*/plans_seed*.json"))
    val = TestSet.load(expand_globs(p.detector.val), cfg.image_root)
    preds = load_predictions(val, a.detections)
    splits = [{"dataset": str(f), "image_root": cfg.image_root} for f in expand_globs(p.detector.val)]
    probe = build_test_set(splits, p.filter, p.perturb, p.refine3d.seed, 0)
    for model in models:
        for guard in a.guards:
            dec = make_decider(f"gainhead:{model}")
            set_guard(dec, guard)
            res = refine_all(val, preds, dec, cfg.t_max, None, cfg.chunk, False)
            val_ap = ap3d(val, refined_predictions(preds, res, dec.name), cfg.groups)["overall"]["AP3D"]
            row = {"benchmark": "plan_guard", "model": model, "guard": guard, "val_AP3D": val_ap}
            print(json.dumps({**row, "probe": probe_errors(probe, dec, p)}), flush=True)


if __name__ == "__main__":
    main()

"""Closed-set rows for a few backends without the whole evaluate_closed_set stage: refine the
detector's predictions of one split with each backend spec and print one JSON line per spec
(AP3D and its change overall and per sub-dataset, the paired image-bootstrap 95 % CI, the calls per
object, the mean change of 3D IoU). For comparing a candidate model (a gain head trained with
other params, say) with the committed rows: choose on `--split val`, then score `--split test`
once per configuration and say how many were tried.

    .venv/bin/python benchmarks/closed_set_rows.py [--params params.yaml] [--split test|val] \
        [--detections data/detections] [--boot 500] SPEC [SPEC ...]

Needs the detector's predictions (stage detect) and the specs' model files; reads only
params.yaml's `experiments` (test files, groups, T_max, chunk) and `detector.val`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from refineany3d.config import Params
from refineany3d.detector.train import expand_globs
from refineany3d.eval.bootstrap import paired_bootstrap
from refineany3d.experiments.closed_set import iou_change, load_predictions, termination
from refineany3d.experiments.common import TestSet, ap3d, evaluated_only, matched_gt, refine_all, refined_predictions
from refineany3d.refine.backends import make_decider


def per_dataset_delta(after: dict, before: dict) -> dict:
    return {k: round((v["AP3D"] or 0.0) - (before["per_dataset"][k]["AP3D"] or 0.0), 2) for k, v in after.items()}


def score(spec: str, test: TestSet, preds: list[dict], gts, before: dict, cfg, n_boot: int) -> dict:
    """One backend's row on the split."""
    t0 = time.perf_counter()
    decider = make_decider(spec, threads=cfg.threads)
    results = refine_all(test, preds, decider, cfg.t_max, None, cfg.chunk, False)
    refined = refined_predictions(preds, results, decider.name)
    after = ap3d(test, refined, cfg.groups)
    names = [test.name_of(k) for k in range(len(test.datasets))]
    ci = paired_bootstrap(test.datasets, preds, refined, n_boot, 0, names=names)
    return {
        "spec": spec,
        "AP3D": after["overall"]["AP3D"],
        "delta": round(after["overall"]["AP3D"] - before["overall"]["AP3D"], 2),
        "delta_ci": ci["overall"],
        "per_dataset_delta": per_dataset_delta(after["per_dataset"], before),
        "mean_calls": termination(results)["mean_calls"],
        "mean_delta_iou": iou_change(preds, [r.box for r in results], gts)["mean_delta_iou"],
        "seconds": round(time.perf_counter() - t0, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("specs", nargs="+", help="backend specs (refineany3d.refine.backends)")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--split", choices=["test", "val"], default="test")
    ap.add_argument("--detections", type=Path, default=Path("data/detections"))
    ap.add_argument("--boot", type=int, default=500, help="bootstrap resamples")
    args = ap.parse_args()
    p = Params.from_yaml(args.params)
    cfg = p.experiments
    files = expand_globs(cfg.test if args.split == "test" else p.detector.val)
    test = TestSet.load(files, cfg.image_root)
    preds = load_predictions(test, args.detections)
    gts = evaluated_only(preds, matched_gt(test, preds, cfg.oracle_match_iou))
    before = ap3d(test, preds, cfg.groups)
    base = {k: v["AP3D"] for k, v in before["per_dataset"].items()}
    print(json.dumps({"split": args.split, "spec": "detector", "AP3D": before["overall"]["AP3D"], "per_dataset": base}))
    for spec in args.specs:
        print(json.dumps({"split": args.split, **score(spec, test, preds, gts, before, cfg, args.boot)}), flush=True)


if __name__ == "__main__":
    main()

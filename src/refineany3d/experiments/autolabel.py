"""Experiment (b), auto-labels (paper §5.4, Table "auto-label"): the same detector recipe trained
on GT labels, on the auto-labeler's pseudo-labels and on the refined pseudo-labels, evaluated
by AP3D on the test files; plus the quality of the pseudo-labels themselves (the test files'
auto-labels as predictions, raw and refined) and their depth error on the training images.

Inputs: the GT detector's test predictions (stage `detect`), the retrained detectors' (stage
`retrain`), the auto-labels (stage `autolabel`). Output: metrics/autolabel.json.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write_json
from ..io.omni3d import annotation_box, load_omni3d, load_results
from .closed_set import display_name, load_predictions, make_backends, stand_in_note
from .common import TestSet, ap3d, kitti_ap, refine_all, refined_predictions

PAPER = {"GT": [32.06, 23.98, 20.64], "LabelAny3D": [13.57, 11.78, 10.27], "refined": [15.76, 14.15, 10.99],
         "source": "paper Table auto-label (MonoCoP on KITTI val, AP3D Easy / Mod. / Hard)"}


def label_depth_error(label_files: list[Path], gt_files: list[Path]) -> dict:
    """Median / mean |z - z*| / z* of label files against the GT files (by annotation id)."""
    gt = {}
    for f in gt_files:
        gt.update({int(a["id"]): a for a in load_omni3d(f).annotations})
    errs = []
    for f in label_files:
        for lab in load_omni3d(f).annotations:
            box = annotation_box(gt.get(int(lab["id"]), {"valid3D": False}))
            if box is not None:
                errs.append(abs(float(lab["center_cam"][2]) - box.depth) / box.depth)
    e = np.array(errs)
    return {"n": int(len(e)), "rel_err_median": round(float(np.median(e)), 4) if len(e) else None,
            "rel_err_mean": round(float(np.mean(e)), 4) if len(e) else None}


def test_labels(test: TestSet, autolabel_dir: Path) -> list[dict]:
    preds = []
    for f in test.files:
        preds += load_results(autolabel_dir / f"{f.stem}_results.json")[0]
    return preds


def run_autolabel_experiment(cfg, det_dir: Path, retrain_dir: Path, autolabel_dir: Path, train_files: list[Path],
                             backend: str, metrics_dir: Path, progress: bool = True) -> dict:
    from ..detector.train import expand_globs

    test = TestSet.load(expand_globs(cfg.test), cfg.image_root)
    rows = {}
    for name, folder in (("gt", det_dir), ("autolabel", retrain_dir / "detections_autolabel"),
                         ("refined_autolabel", retrain_dir / "detections_refined")):
        preds = load_predictions(test, Path(folder))
        rows[name] = {"labels": name, "ap3d": ap3d(test, preds, cfg.groups),
                      "kitti": kitti_ap(test, cfg.kitti_dataset, preds, metrics_dir, "loose")}
    labels = test_labels(test, autolabel_dir)
    (spec, decider), = make_backends([backend], [], cfg.threads)[0]
    refined = refined_predictions(labels, refine_all(test, labels, decider, cfg.t_max, None, cfg.chunk, progress),
                                  decider.name)
    record = {"experiment": "autolabel", "refine_backend": {"spec": spec, "backend": display_name(spec, decider),
                                                            "stand_in": stand_in_note(decider.name)},
              "detectors": rows,
              "label_quality_test": {"autolabel": ap3d(test, labels, cfg.groups), "refined_autolabel": ap3d(test, refined, cfg.groups)},
              "label_depth_error_train": {
                  "autolabel": label_depth_error([autolabel_dir / f.name for f in train_files], train_files),
                  "refined_autolabel": label_depth_error([retrain_dir / "autolabels_refined" / f.name for f in train_files],
                                                         train_files)},
              "paper": PAPER}
    atomic_write_json(Path(metrics_dir) / "autolabel.json", record, indent=1)
    return record


__all__ = ["PAPER", "label_depth_error", "run_autolabel_experiment"]

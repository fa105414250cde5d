"""Experiment (b), auto-labels (paper §5.4, Table "auto-label"): the same detector recipe trained
on GT labels, on the auto-labeler's pseudo-labels and on the refined pseudo-labels, evaluated
by AP3D on the test files; plus the quality of the pseudo-labels themselves (the test files'
auto-labels as predictions, raw and refined) and their depth error on the training images.

Inputs: the GT detector's test predictions (stage `detect`), the retrained detectors' of every
seed (stage `retrain`: data/retrain/seed<s>/detections_{autolabel,refined}), the auto-labels
(stage `autolabel`) and the refined ones (stage `refine`: data/refined/autolabels). Output:
metrics/autolabel.json, with the retrain gain (refined minus raw auto-labels) per seed, overall
and per sub-dataset, its mean and spread, and whether every seed shows it. `detectors` holds the
first seed's full AP3D rows (the report's table).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write_json
from ..io.omni3d import annotation_box, load_omni3d
from .closed_set import depth_stats, display_name, load_predictions, make_backends, stand_in_note
from .common import TestSet, ap3d, kitti_ap

PAPER = {
    "GT": [32.06, 23.98, 20.64],
    "LabelAny3D": [13.57, 11.78, 10.27],
    "refined": [15.76, 14.15, 10.99],
    "source": "paper Table auto-label (MonoCoP on KITTI val, AP3D Easy / Mod. / Hard)",
}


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
    return {
        "n": int(len(e)),
        "rel_err_median": round(float(np.median(e)), 4) if len(e) else None,
        "rel_err_mean": round(float(np.mean(e)), 4) if len(e) else None,
    }


def test_labels(test: TestSet, autolabel_dir: Path) -> list[dict]:
    """The auto-labeler's results for the test files (`<stem>_results.json`)."""
    return load_predictions(test, autolabel_dir, "_results")


def seed_folders(retrain_dir: Path) -> dict[str, Path]:
    """seed name -> its folder of test predictions: data/retrain/seed<s>/ (the retrain stage's
    seeds, in its retrain.json order), or the retrain folder itself for a one-seed layout."""
    import json

    info = retrain_dir / "retrain.json"
    seeds = json.loads(info.read_text()).get("seeds") if info.is_file() else None
    if seeds:
        return {f"seed{s}": retrain_dir / f"seed{s}" for s in seeds}
    return {"seed": retrain_dir}


def results_depth_error(test: TestSet, preds: list[dict]) -> dict:
    """Median |z - z*| / z* of predictions made from GT annotations (their ann_id) against that GT."""

    gts = [test.anns.get(int(p.get("ann_id", -1))) for p in preds]
    gts = [g if g is not None and annotation_box(g) is not None else None for g in gts]
    d = depth_stats(preds, gts, np.array([float(p["center_cam"][2]) for p in preds]))
    return {"n": d["n"], "rel_err_median": d.get("rel_err_median")}


def gain_summary(per_seed: dict[str, dict]) -> dict:
    """The retrain gain (refined minus raw auto-labels) per seed, overall and per sub-dataset."""
    gains = {k: v["refined"]["overall"] - v["autolabel"]["overall"] for k, v in per_seed.items()}
    datasets = sorted({d for v in per_seed.values() for d in v["autolabel"]["per_dataset"]})
    per_ds = {
        d: {k: round(v["refined"]["per_dataset"][d] - v["autolabel"]["per_dataset"][d], 2) for k, v in per_seed.items()}
        for d in datasets
    }
    g = np.array(list(gains.values()))
    return {
        "per_seed": {k: round(v, 2) for k, v in gains.items()},
        "mean": round(float(g.mean()), 2),
        "sd": round(float(g.std(ddof=1)), 2) if len(g) > 1 else None,
        "min": round(float(g.min()), 2),
        "max": round(float(g.max()), 2),
        "every_seed_positive": bool(np.all(g > 0)),
        "per_dataset": per_ds,
        "every_seed_every_dataset_non_negative": bool(all(x >= 0 for r in per_ds.values() for x in r.values())),
    }


def seed_rows(test: TestSet, det_dir: Path, retrain_dir: Path, cfg, metrics_dir: Path) -> tuple[dict, dict]:
    """(the first seed's full rows incl. the GT detector, {seed: overall / per-dataset AP3D})."""

    def score(folder: Path, with_kitti: bool) -> dict:
        preds = load_predictions(test, folder)
        row = {"ap3d": ap3d(test, preds, cfg.groups)}
        if with_kitti:
            row["kitti"] = kitti_ap(test, cfg.kitti_dataset, preds, metrics_dir, "loose")
        return row

    rows = {"gt": {"labels": "gt", **score(det_dir, True)}}
    per_seed = {}
    for k, (name, folder) in enumerate(seed_folders(retrain_dir).items()):
        cells = {}
        for labels, sub in (("autolabel", "detections_autolabel"), ("refined", "detections_refined")):
            r = score(folder / sub, k == 0)
            key = "refined_autolabel" if labels == "refined" else labels
            if k == 0:
                rows[key] = {"labels": key, "seed": name, **r}
            cells[labels] = {
                "overall": r["ap3d"]["overall"]["AP3D"],
                "per_dataset": {d: v["AP3D"] for d, v in r["ap3d"]["per_dataset"].items()},
            }
        per_seed[name] = cells
    return rows, per_seed


def run_autolabel_experiment(
    cfg,
    det_dir: Path,
    retrain_dir: Path,
    autolabel_dir: Path,
    refined_dir: Path,
    train_files: list[Path],
    backend: str,
    metrics_dir: Path,
) -> dict:
    from ..detector.train import expand_globs

    test = TestSet.load(expand_globs(cfg.test), cfg.image_root)
    rows, per_seed = seed_rows(test, Path(det_dir), Path(retrain_dir), cfg, Path(metrics_dir))
    labels, refined = test_labels(test, autolabel_dir), test_labels(test, refined_dir)
    ((spec, decider),) = make_backends([backend], [], cfg.threads)[0]  # its name and stand-in note
    record = {
        "experiment": "autolabel",
        "refine_backend": {
            "spec": spec,
            "backend": display_name(spec, decider),
            "stand_in": stand_in_note(decider.name),
        },
        "detectors": rows,
        "seeds": per_seed,
        "retrain_gain": gain_summary(per_seed),
        "label_quality_test": {
            "autolabel": ap3d(test, labels, cfg.groups),
            "refined_autolabel": ap3d(test, refined, cfg.groups),
        },
        "label_depth_error_test": {
            "autolabel": results_depth_error(test, labels),
            "refined_autolabel": results_depth_error(test, refined),
        },
        "label_depth_error_train": {
            "autolabel": label_depth_error([autolabel_dir / f.name for f in train_files], train_files),
            "refined_autolabel": label_depth_error([Path(refined_dir) / f.name for f in train_files], train_files),
        },
        "paper": PAPER,
    }
    atomic_write_json(Path(metrics_dir) / "autolabel.json", record, indent=1)
    return record


__all__ = [
    "PAPER",
    "gain_summary",
    "label_depth_error",
    "results_depth_error",
    "run_autolabel_experiment",
    "seed_folders",
]

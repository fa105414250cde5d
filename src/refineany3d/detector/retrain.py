"""The `retrain` stage (paper §5.4, Table "auto-label"): refine the auto-labels, then train the
same detector recipe on (a) the auto-labels and (b) the refined auto-labels, and predict the test
files with each. The GT-trained detector is the `detect` stage's (same recipe, same params).

    from refineany3d.detector.retrain import retrain
    summary = retrain(det_cfg, backend, "data/autolabels", test_files, "data/omni3d", out_root)

1. Refine: every `<Name>_train_results.json` of the auto-labeler is refined with `backend`
   (refineany3d.refine.predictions.refine_predictions; only the depth moves, along the ray) and
   turned back into a dataset JSON: `<out>/autolabels_refined/<Name>_train.json` (each label's
   3D box replaced, a `refine` entry with the backend and tokens added).
2. For every seed of `seeds` (params autolabel.retrain_seeds; a gain counts only where every
   seed shows it): train on `<autolabels>/<Name>_train.json` -> `<models>/seed<s>/detector_autolabel/`,
   and on the refined ones -> `<models>/seed<s>/detector_refined/` (detector.* params with that
   seed; the last epoch is kept, the GT val split is only scored).
3. Predict the test files -> `<out>/seed<s>/detections_autolabel/`, `<out>/seed<s>/detections_refined/`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import DetectorConfig
from ..errors import DataError
from ..io.atomic import atomic_write_json
from ..io.omni3d import Omni3DDataset, load_omni3d, load_results, prediction_box, save_omni3d


def refined_dataset(labels: Omni3DDataset, refined: list[dict]) -> tuple[Omni3DDataset, dict]:
    """The label dataset with each label's 3D box replaced by its refined prediction (by ann_id)."""
    by_id = {int(p["ann_id"]): p for p in refined}
    anns, moved = [], []
    for ann in labels.annotations:
        p = by_id.get(int(ann["id"]))
        if p is None:
            raise DataError(labels.path, f"annotation {ann['id']}", "no refined prediction for this auto-label")
        box = prediction_box(p)
        moved.append(abs(box.depth - float(ann["center_cam"][2])))
        anns.append({**ann, **box.to_json(), "depth": box.depth, "refine": p.get("refine", {})})
    out = Omni3DDataset(dict(labels.info, refined=True), labels.images, labels.categories, anns, dict(labels.extra))
    return out, {
        "labels": len(anns),
        "moved": int(np.sum(np.array(moved) > 0)),
        "mean_abs_move_m": round(float(np.mean(moved)), 4) if moved else 0.0,
    }


def refine_labels(
    autolabel_dir: Path,
    train_files: list[Path],
    image_root: Path,
    backend: str,
    out_dir: Path,
    t_max: int,
    threads: int,
    progress: bool,
) -> dict:
    """Refine the auto-labels of each training file; writes the refined dataset JSONs."""
    from ..refine.predictions import refine_predictions

    summary = {}
    for gt_file in train_files:
        name = gt_file.stem
        labels_path, results_path = autolabel_dir / f"{name}.json", autolabel_dir / f"{name}_results.json"
        refined_path = out_dir / f"{name}_results.json"
        s = refine_predictions(
            results_path, gt_file, image_root, backend, refined_path, t_max, threads=threads, progress=progress
        )
        ds, info = refined_dataset(load_omni3d(labels_path), load_results(refined_path)[0])
        save_omni3d(ds, out_dir / f"{name}.json")
        summary[name] = {**info, "backend": s["backend"], "mean_calls": round(s["mean_calls"], 3)}
    return summary


def retrain(
    cfg: DetectorConfig,
    backend: str,
    autolabel_dir: str | Path,
    test_files: list[Path],
    image_root: str | Path,
    out_root: str | Path,
    t_max: int = 2,
    progress: bool = True,
    model_root: str | Path | None = None,
    seeds: Sequence[int] = (0,),
) -> dict:
    """Steps 1-3 above; writes <out_root>/retrain.json and returns it. Models go to model_root
    (default out_root)/seed<s>/detector_{autolabel,refined}."""
    autolabel_dir, image_root, out_root = Path(autolabel_dir), Path(image_root), Path(out_root)
    model_root = Path(model_root) if model_root is not None else out_root
    from .train import expand_globs

    gt_train = expand_globs(cfg.train)
    summary = {
        "backend": backend,
        "seeds": [int(s) for s in seeds],
        "refine_labels": refine_labels(
            autolabel_dir, gt_train, image_root, backend, out_root / "autolabels_refined", t_max, cfg.threads, progress
        ),
    }
    for seed in seeds:
        summary[f"seed{seed}"] = train_pair(
            replace(cfg, seed=int(seed)),
            gt_train,
            autolabel_dir,
            test_files,
            image_root,
            out_root,
            model_root / f"seed{seed}",
            out_root / f"seed{seed}",
            progress,
        )
    atomic_write_json(out_root / "retrain.json", summary, indent=1)
    return summary


def train_pair(
    cfg: DetectorConfig,
    gt_train: list[Path],
    autolabel_dir: Path,
    test_files: list[Path],
    image_root: Path,
    out_root: Path,
    model_dir: Path,
    pred_dir: Path,
    progress: bool,
) -> dict:
    """One seed: the detector trained on the auto-labels and on the refined ones, each predicting the test files."""
    from .predict import predict_files
    from .train import expand_globs, train_detector

    val = expand_globs(cfg.val) if cfg.val else []
    out = {}
    for labels, folder in (("autolabel", autolabel_dir), ("refined", out_root / "autolabels_refined")):
        files = [folder / f.name for f in gt_train]
        run = train_detector(cfg, files, val, image_root, model_dir / f"detector_{labels}", progress, labels=labels)
        pred = predict_files(
            model_dir / f"detector_{labels}", cfg, test_files, image_root, pred_dir / f"detections_{labels}", progress
        )
        out[labels] = {
            "train": run["train"],
            "final_val": run["final_val"],
            "seconds": run["seconds"],
            "predictions": pred["predictions"],
            "seed": cfg.seed,
        }
    return out


__all__ = ["refine_labels", "refined_dataset", "retrain", "train_pair"]

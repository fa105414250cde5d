"""Cross-fitted detector predictions on the TRAIN split (stage crossfit; issue 12, item 2).

A second stage trained on the first stage's own outputs (Shift R-CNN, Cascade R-CNN) needs
detector boxes on its training images that look like the ones it meets at test time: boxes from
a detector that never saw those images. K-fold over each train file's images (seeded): detector k
is trained on the other K - 1 folds (same detector params as stage detect) and predicts fold k
with the GT 2D boxes, as stage detect does on val / test. Every train object therefore gets a
realistic detector box, occluded and truncated ones included.

    crossfit_predictions(cfg, train_files, image_root, folds=4, seed=0, out_dir="data/crossfit")
    -> out_dir/<Name>_train.json (Omni3D results, all folds merged) + out_dir/folds/<k>/...
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import DetectorConfig
from ..io.atomic import atomic_write_json


def fold_of_images(image_ids: Sequence[int], folds: int, seed: int) -> dict[int, int]:
    """A seeded, balanced fold index per image id."""
    ids = sorted(int(i) for i in image_ids)
    order = np.random.default_rng(seed).permutation(len(ids))
    return {ids[j]: int(k % folds) for k, j in enumerate(order)}


def subset_json(raw: dict, keep: set[int]) -> dict:
    """The dataset JSON restricted to the given image ids (annotations follow their image)."""
    return {
        **raw,
        "images": [im for im in raw["images"] if int(im["id"]) in keep],
        "annotations": [a for a in raw.get("annotations", []) if int(a["image_id"]) in keep],
    }


def write_folds(train_files: Sequence[Path], folds: int, seed: int, work: Path) -> list[tuple[list[Path], list[Path]]]:
    """Per fold k: (its training JSONs = the other folds, its held-out JSONs), one per train file."""
    out: list[tuple[list[Path], list[Path]]] = [([], []) for _ in range(folds)]
    for f in train_files:
        raw = json.loads(Path(f).read_text())
        fold = fold_of_images([im["id"] for im in raw["images"]], folds, seed)
        for k in range(folds):
            held = {i for i, v in fold.items() if v == k}
            tr, te = work / str(k) / "train" / Path(f).name, work / str(k) / "held" / Path(f).name
            atomic_write_json(tr, subset_json(raw, set(fold) - held))
            atomic_write_json(te, subset_json(raw, held))
            out[k][0].append(tr)
            out[k][1].append(te)
    return out


def crossfit_predictions(
    cfg: DetectorConfig,
    train_files: Sequence[Path],
    image_root: str | Path,
    folds: int,
    seed: int,
    out_dir: str | Path,
    progress: bool = True,
) -> dict:
    """Train K detectors, predict each held-out fold, merge per train file; returns a summary."""
    from .predict import predict_files
    from .train import train_detector

    if folds < 2:
        raise ValueError(f"crossfit needs >= 2 folds, got {folds}")
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    work = out_dir / "folds"
    if work.exists():
        shutil.rmtree(work)
    plan = write_folds(train_files, folds, seed, work)
    merged: dict[str, list[dict]] = {Path(f).name: [] for f in train_files}
    runs = []
    fold_cfg = replace(cfg, seed=cfg.seed + 1000 * seed)
    for k, (tr, held) in enumerate(plan):
        model_dir = work / str(k) / "model"
        run = train_detector(fold_cfg, tr, [], image_root, model_dir, progress, labels=f"gt-crossfit{k}")
        pred_dir = work / str(k) / "pred"
        predict_files(model_dir, fold_cfg, held, image_root, pred_dir, progress)
        for f in held:
            merged[f.name] += json.loads((pred_dir / f.name).read_text())
        runs.append({"fold": k, "train_objects": run["train"]["objects"], "seconds": run["seconds"]})
    for name, preds in merged.items():
        atomic_write_json(out_dir / name, preds)
    return {
        "folds": folds,
        "seed": seed,
        "runs": runs,
        "predictions": {n: len(p) for n, p in merged.items()},
        "seconds": round(time.perf_counter() - t0, 1),
    }


__all__ = ["crossfit_predictions", "fold_of_images"]

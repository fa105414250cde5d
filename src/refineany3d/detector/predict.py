"""Run the trained detector on dataset images and write Omni3D results JSON (stage `detect`).

    from refineany3d.detector.predict import predict_files
    summary = predict_files("models/detector", cfg, [Path(".../SynthStreet_test.json")], "data/omni3d",
                            "data/detections")

One results file per dataset file, named like it (`<out>/SynthStreet_test.json`): a record per 2D
box (GT boxes by default - "w/ GT 2D box" - or the supplied 2D detections) with the predicted
3D box (`refineany3d.io.make_prediction`: bbox XYWH = the 2D box, bbox3D, center_cam,
dimensions, pose, depth), score = 2D score x exp(-b) (the depth-uncertainty confidence), and
`ann_id` (the GT annotation whose 2D box it used, -1 for detections), `detector` (the model
name and label set). 2D boxes that cannot be predicted (too small) are counted in the summary.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..categories import NAME_TO_ID, category_id
from ..config import DetectorConfig
from ..geometry.box import Box3D
from ..io.omni3d import load_omni3d, make_prediction, save_results
from .data import ObjectTable, read_objects
from .encoding import Priors, decode_boxes
from .model import Mono3DNet, load_detector
from .train import Batches, predict_outputs

MODEL_NAME = "mono3d-cnn"


def predict_table(
    model: Mono3DNet, priors: Priors, table: ObjectTable, cfg: DetectorConfig
) -> tuple[list[Box3D], np.ndarray]:
    """Boxes and scores (N,) of every row of an (unlabelled) object table."""
    if len(table) == 0:
        return [], np.zeros(0)
    batches = Batches(table, priors, cfg)
    out = predict_outputs(model, batches)
    boxes = decode_boxes(out, table.K, table.box2d, batches.prior)
    b = np.exp(np.clip(out["log_b"], -4.0, 4.0))  # Laplace scale of the log-depth
    return boxes, table.score2d * np.exp(-b)


def category_ids(path: Path) -> dict[str, int]:
    """name -> id of a dataset file's categories (falls back to the global Omni3D table)."""
    ds = load_omni3d(path)
    return {c["name"]: int(c["id"]) for c in ds.categories}


def records(table: ObjectTable, boxes: list[Box3D], scores: np.ndarray, ids: dict[str, int], labels: str) -> list[dict]:
    out = []
    for i, (box, s) in enumerate(zip(boxes, scores)):
        name = table.category[i]
        cid = ids.get(name, NAME_TO_ID.get(name))
        cid = category_id(name) if cid is None else cid
        out.append(
            make_prediction(
                int(table.image_id[i]),
                cid,
                name,
                box,
                float(s),
                table.box2d[i],
                ann_id=int(table.ann_id[i]),
                detector=f"{MODEL_NAME}[{labels}]",
            )
        )
    return out


def predict_files(
    model_path: str | Path,
    cfg: DetectorConfig,
    files: list[Path],
    image_root: str | Path,
    out_dir: str | Path,
    progress: bool = True,
) -> dict:
    """Predict every file; returns {file stem: {predictions, skipped boxes}} plus totals."""
    from tqdm import tqdm

    torch.set_num_threads(cfg.threads)
    model, priors, ckpt = load_detector(model_path)
    labels = str(ckpt.get("labels", "gt"))
    detections = None if cfg.boxes2d == "gt" else cfg.boxes2d
    summary = {"files": {}, "boxes2d": cfg.boxes2d, "labels": labels}
    for path in tqdm(files, desc="detect", unit="file", disable=not progress):
        table = read_objects(
            [path],
            image_root,
            cfg.box2d_field,
            cfg.crop_size,
            cfg.crop_margin,
            cfg.min_box_px,
            labelled=False,
            detections=detections,
        )
        boxes, scores = predict_table(model, priors, table, cfg)
        save_results(records(table, boxes, scores, category_ids(path), labels), Path(out_dir) / path.name)
        summary["files"][path.stem] = {"predictions": len(boxes), "skipped": len(table.rejects)}
    summary["predictions"] = sum(f["predictions"] for f in summary["files"].values())
    summary["skipped"] = sum(f["skipped"] for f in summary["files"].values())
    return summary


__all__ = ["MODEL_NAME", "predict_files", "predict_table", "train_and_predict"]


def train_and_predict(
    cfg: DetectorConfig,
    model_dir: str | Path,
    out_dir: str | Path,
    metrics_out: str | Path | None = None,
    progress: bool = True,
) -> dict:
    """The `detect` stage: train on detector.train (GT labels), predict detector.predict files;
    writes model_dir/{detector.pt, run.json}, out_dir/<file>.json and the metrics summary."""
    from ..io.atomic import atomic_write_json
    from .train import expand_globs, train_detector

    run = train_detector(
        cfg,
        expand_globs(cfg.train),
        expand_globs(cfg.val) if cfg.val else [],
        cfg.image_root,
        model_dir,
        progress,
        labels="gt",
    )
    pred = predict_files(model_dir, cfg, expand_globs(cfg.predict), cfg.image_root, out_dir, progress)
    record = {
        "model": MODEL_NAME,
        "labels": "gt",
        "boxes2d": cfg.boxes2d,
        "train": run["train"],
        "parameters": run["parameters"],
        "final_val": run["final_val"],
        "train_seconds": run["seconds"],
        "predictions": pred,
    }
    if metrics_out:
        atomic_write_json(metrics_out, record, indent=1)
    return record

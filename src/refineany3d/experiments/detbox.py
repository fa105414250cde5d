"""The decision CNN trained on the detector's OWN boxes (stages `detbox_samples`, `train_detbox`;
issue 12, item 2 for the visual model).

The paper's classifier (and this project's CPU stand-in) is trained on perturbed GT boxes: exact
dims, a depth error only, one crop cut from the GT 2D box. A detector's boxes are unlike them:
wrong dims too, occluded and truncated objects, the crop cut from the detector's own 2D box. Shift
R-CNN / Cascade R-CNN's fix is to train the second stage on the first stage's outputs. Here:

* states: every CROSS-FITTED detector box of the train split (stage crossfit: detectors that never
  saw those images) matched to its GT, and (detbox.with_moves) its copies moved along its own ray
  by each of the 6 moving actions (what a second call meets); the crop is cut exactly as at
  inference (`CropSpec.around` the detector's 2D box, refine.predictions.prediction_box2d);
* label: the action of largest 3D-IoU gain with GT (refine.gainhead.action_gains), `<depth_ok>`
  unless that gain exceeds detbox.label_margin: the label says what helps THIS box, dims error
  included, not only where the GT depth is;
* training: the camera-aware recipe (decision.context on), every epoch drawing detbox.share of its
  rows from these samples and the rest from the paper's slot samples (decision.train.mix_in), so
  that Refine3D holds; validation on the same held-out perturbed-GT objects as the twins.

It is still the CPU STAND-IN for the VLM, and a new backend file (models/decision_det.onnx) usable
wherever a decision model is. Only train-split GT is read here; val and test are never touched.

    python -m stages.detbox_samples --crossfit data/crossfit --out data/detbox
    python -m stages.train_detbox --samples data/samples.parquet --crops data/crops --detbox data/detbox \
        --model models/decision_det --onnx models/decision_det.onnx --metrics metrics/detbox.json
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa

from ..actions import Action
from ..geometry.box import Box3D
from ..io.atomic import atomic_write_json
from ..render import CropSpec
from .common import TestSet, evaluated_only, matched_gt

STAGE = "detbox_samples"
MODEL_NAME = "decision-cnn trained on detector boxes (stand-in for the VLM)"
SHARD = 1000  # crops of image ids k*SHARD ... (k+1)*SHARD-1 share a folder
_F3, _F9 = pa.list_(pa.float64(), 3), pa.list_(pa.float64(), 9)
SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("ann_id", pa.int64()),
        ("image_id", pa.int64()),
        ("slot", pa.int32()),
        ("r", pa.float64()),
        ("target_direction", pa.int32()),
        ("target_magnitude", pa.int32()),
        ("target_tokens", pa.string()),
        ("start", pa.string()),
        ("best_gain", pa.float64()),
        ("depth", pa.float64()),
        ("gt_depth", pa.float64()),
        ("s_obj", pa.float64()),
        ("center_cam", _F3),
        ("dimensions", _F3),
        ("R_cam", _F9),
        ("K", _F9),
        ("crop_path", pa.string()),
        ("crop_x0", pa.float64()),
        ("crop_y0", pa.float64()),
        ("crop_scale", pa.float64()),
        ("crop_size", pa.int32()),
        ("category_name", pa.string()),
        ("score", pa.float64()),
        ("dataset", pa.string()),
        ("split", pa.string()),
    ]
)


def best_labels(states: list[Box3D], gt: Box3D, margin: float) -> tuple[list[Action], np.ndarray]:
    """Per state: the action of largest IoU gain (`<depth_ok>` unless it gains > margin), and (S, 7) gains."""
    from ..refine.gainhead import action_gains, best_actions

    gains = action_gains(states, [gt] * len(states))  # (S, 7)
    return best_actions(gains, eps=margin), gains


def object_states(box: Box3D, with_moves: bool) -> list[tuple[str, Box3D]]:
    """The detector's box, then (with_moves) its copies moved by each moving action."""
    from ..refine.gainhead import MOVES, moved

    return [("detector", box)] + ([(a.tokens, moved(box, a)) for a in MOVES] if with_moves else [])


def state_row(key: str, k: int, state: tuple[str, Box3D], action: Action, gain: np.ndarray, ctx: dict) -> dict:
    """One samples.parquet-compatible row (slot -1: a fixed box, never re-drawn by the augmentation)."""
    start, box = state
    gt, t = ctx["gt"], ctx["transform"]
    return {
        "sample_id": f"{key}_{k}",
        "ann_id": int(ctx["ann"]["id"]),
        "image_id": int(ctx["image_id"]),
        "slot": -1,
        "r": float((box.depth - gt.depth) / box.s_obj),
        "target_direction": int(action.direction),
        "target_magnitude": int(action.magnitude),
        "target_tokens": action.tokens,
        "start": start,
        "best_gain": float(gain[action.index]),
        "depth": float(box.depth),
        "gt_depth": float(gt.depth),
        "s_obj": float(box.s_obj),
        "center_cam": [float(v) for v in box.center],
        "dimensions": [float(v) for v in box.dims],
        "R_cam": [float(v) for v in np.asarray(box.R).reshape(-1)],
        "K": [float(v) for v in np.asarray(ctx["K"]).reshape(-1)],
        "crop_path": ctx["crop_path"],
        **t.to_dict(),
        "category_name": str(ctx["pred"].get("category_name", "")),
        "score": float(ctx["pred"]["score"]),
        "dataset": ctx["dataset"],
        "split": "train",
    }


def reject(i: int, pred: dict, reason: str, ann_id: int = -1) -> dict:
    return {
        "stage": STAGE,
        "ann_id": ann_id,
        "record": f"crossfit prediction[{i}] (image {pred.get('image_id')})",
        "reason": reason,
    }


def usable(i: int, pred: dict, gt: dict | None) -> str:
    """'' when prediction i can be a training state, else why not."""
    if gt is None:
        return "no evaluated-class GT match (3D IoU >= 0.5 or its ann_id)"
    if pred.get("score") is None:
        return "prediction has no score"
    return ""


def image_rows(test: TestSet, image_id: int, items: list, crops: Path, spec: CropSpec, cfg, quality: int):
    """The rows and rejects of the usable predictions of one image; writes one crop per prediction."""
    from ..curation.perturb import encode_jpeg, write_image_file
    from ..imagefile import read_rgb
    from ..io.omni3d import annotation_box, prediction_box
    from ..refine.predictions import prediction_box2d
    from ..render import crop_image

    cam = test.camera(image_id)
    rgb = read_rgb(test.image_root / test.images[image_id]["file_path"])
    rows, rejects = [], []
    for i, pred, ann in items:
        box = prediction_box(pred)
        try:
            transform = spec.around(prediction_box2d(pred, box, cam))
        except ValueError as e:
            rejects.append(reject(i, pred, str(e), int(ann["id"])))
            continue
        rel = f"{image_id // SHARD:05d}/{image_id}_{i}.jpg"
        (crops / rel).parent.mkdir(parents=True, exist_ok=True)
        write_image_file(crops / rel, encode_jpeg(crop_image(rgb, transform), quality))
        ctx = {
            "gt": annotation_box(ann),
            "transform": transform,
            "ann": ann,
            "image_id": image_id,
            "K": cam.K,
            "crop_path": rel,
            "pred": pred,
            "dataset": test.name_of(test.owner[image_id]),
        }
        states = object_states(box, cfg.with_moves)
        actions, gains = best_labels([s for _, s in states], ctx["gt"], cfg.label_margin)
        rows += [state_row(f"det{i}", k, s, a, g, ctx) for k, (s, a, g) in enumerate(zip(states, actions, gains))]
    return rows, rejects


def group_predictions(test: TestSet, preds: list[dict]) -> tuple[dict[int, list], list[dict]]:
    """Usable predictions grouped by image (i, pred, GT annotation), and the rejects of the others."""
    gts = evaluated_only(preds, matched_gt(test, preds))
    groups: dict[int, list] = {}
    rejects = []
    for i, (p, g) in enumerate(zip(preds, gts)):
        why = usable(i, p, g)
        if why:
            rejects.append(reject(i, p, why))
        else:
            groups.setdefault(int(p["image_id"]), []).append((i, p, g))
    return groups, rejects


def build_detbox_samples(
    train_files: list[Path],
    image_root: Path,
    crossfit_dir: Path,
    spec: CropSpec,
    cfg,
    out: Path,
    quality: int = 95,
    progress: bool = True,
) -> dict:
    """crossfit predictions on train -> out/samples.parquet, out/rejects.parquet, out/crops/; the summary.
    Records in (predictions) = kept objects + rejected predictions."""
    from tqdm import tqdm

    from ..curation.filter import rejects_table
    from ..io.tables import write_parquet
    from .closed_set import load_predictions

    train = TestSet.load(train_files, image_root)
    preds = load_predictions(train, Path(crossfit_dir))
    groups, rejects = group_predictions(train, preds)
    rows: list[dict] = []
    for image_id, items in tqdm(groups.items(), desc="detbox samples", unit="img", disable=not progress):
        r, rj = image_rows(train, image_id, items, out / "crops", spec, cfg, quality)
        rows += r
        rejects += rj
    write_parquet(pa.Table.from_pylist(rows, schema=SCHEMA), out / "samples.parquet")
    write_parquet(rejects_table(rejects), out / "rejects.parquet")
    return summarize(preds, rows, rejects)


def summarize(preds: list[dict], rows: list[dict], rejects: list[dict]) -> dict:
    """Counts (predictions in = objects kept + rejected), the label shares by start state, the reasons."""
    objects = len({(r["image_id"], r["sample_id"].split("_")[0]) for r in rows})
    by_start: dict[str, Counter] = {}
    for r in rows:
        by_start.setdefault("detector" if r["start"] == "detector" else "moved", Counter())[r["target_tokens"]] += 1
    return {
        "predictions": len(preds),
        "objects": objects,
        "rejected": len(rejects),
        "rows": len(rows),
        "labels": {k: dict(sorted(v.items())) for k, v in by_start.items()},
        "reject_reasons": dict(Counter(r["reason"] for r in rejects)),
    }


def read_detbox(folder: Path):
    """The detector-box samples as a decision.data.SampleTable (crop paths under folder/crops)."""
    from ..decision.data import read_samples

    return read_samples(Path(folder) / "samples.parquet", Path(folder) / "crops")


def fit_detbox(
    params,
    samples: Path,
    crops: Path,
    extra,
    run_dir: Path,
    progress: bool,
    seed: int | None = None,
    fusion: dict | None = None,
):
    """The detector-box recipe (the camera-aware decision params, detbox.epochs, detbox.share of every
    epoch from `extra`, the detector-box SampleTable) trained into run_dir; seed None = decision.seed;
    a `fusion` calibration adds the scene inputs (experiments.scenecnn; stored with the model).
    Returns train_decision's run record with the `epochs` it used."""
    from ..decision.train import train_decision

    cfg_d, d, scene = params.detbox, params.decision, fusion is not None
    epochs, share = d.epochs if cfg_d.epochs is None else cfg_d.epochs, cfg_d.share
    if scene:  # the scene recipe's own budget (scenecnn), detbox's where it gives none
        sc = params.scenecnn
        epochs, share = epochs if sc.epochs is None else sc.epochs, share if sc.share is None else sc.share
    cfg = replace(d, context=True, epochs=epochs, seed=d.seed if seed is None else seed)
    meta = {"scene_calibration": fusion} if scene else None
    run = train_decision(
        cfg,
        samples,
        run_dir,
        crops,
        progress,
        crop=params.perturb.crop,
        extra=extra,
        extra_share=share,
        checkpoint_extra=meta,
        scene=scene,
    )
    return {**run, "epochs": epochs, "share": share}


def train_detbox(
    params,
    samples: Path,
    crops: Path,
    detbox: Path,
    model_dir: Path,
    onnx_out: Path,
    metrics_out: Path,
    twin_run: Path | None = None,
    progress: bool = True,
) -> dict:
    """camera-aware decision params + mix-in of the detector-box samples -> train -> ONNX -> metrics_out."""
    from ..decision.export import export_decision
    from .camaware import twin_record

    cfg_d = params.detbox
    extra = read_detbox(detbox)
    run = fit_detbox(params, samples, crops, extra, model_dir, progress)
    epochs = run["epochs"]
    exp = export_decision(params.export, model_dir, samples, onnx_out, None, model_dir / "export.json", crops)
    best = {k: run["best"][k] for k in ("epoch", "DirAcc", "FullAcc")}
    twin = twin_record(twin_run)
    record = {
        "model": MODEL_NAME,
        "epochs": epochs,
        "share": cfg_d.share,
        "label_margin": cfg_d.label_margin,
        "detbox_rows": len(extra),
        "parameters": run["parameters"],
        "train": {"best": best, "seconds": run["seconds"], "samples": run["train"], "extra": run.get("extra")},
        "camera_aware_twin": twin,
        "val_change": None if twin is None else {k: round(best[k] - twin[k], 2) for k in ("DirAcc", "FullAcc")},
        "export": {"parity": exp["parity"], "float": {k: exp["float"][k] for k in ("DirAcc", "FullAcc")}},
        "note": "validation = the twins' held-out perturbed-GT objects; the detector-box rows are train-split only",
    }
    atomic_write_json(metrics_out, record, indent=1)
    return record


__all__ = [
    "MODEL_NAME",
    "best_labels",
    "build_detbox_samples",
    "fit_detbox",
    "object_states",
    "read_detbox",
    "train_detbox",
]

"""The camera-aware decision CNN (stage `train_camaware`; issue 12, item 5): the image-only
decision model's paired twin with camera inputs.

Same samples (data/samples.parquet), same recipe, same seed, same validation objects as
`train_decision`; the only change is decision.context = true: the module also reads, per query,
f-normalised ray-direction channels from K and the crop transform, the crop's angular size and
log(d / s_obj) (refineany3d.decision.context; CAM-Convs' mechanism). What it tests: whether the
camera information that a scale-normalised crop throws away helps the same classifier, first on
Refine3D (all splits, Novel Camera included: the inputs are f-normalised) and then as a
closed-set refiner of the detector's boxes (both via the stages that score every backend).
It is still the CPU STAND-IN for the VLM, trained on perturbed GT boxes only.

    python -m stages.train_camaware --samples data/samples.parquet --crops data/crops \
        --model models/decision_cam --onnx models/decision_cam.onnx --metrics metrics/camaware.json
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from ..decision.context import CONTEXT_FEATURES
from ..io.atomic import atomic_write_json

MODEL_NAME = "decision-cnn camera-aware (stand-in for the VLM)"


def twin_record(path: Path | None) -> dict | None:
    """The image-only twin's validation result (its run.json), when given and present."""
    if path is None or not Path(path).is_file():
        return None
    run = json.loads(Path(path).read_text())
    return {"run": str(path), **{k: run["best"][k] for k in ("epoch", "DirAcc", "FullAcc")}}


def train_camaware(
    params,
    samples: Path,
    crops: Path,
    model_dir: Path,
    onnx_out: Path,
    metrics_out: Path,
    twin_run: Path | None = None,
    progress: bool = True,
) -> dict:
    """decision params + context -> train -> ONNX export (parity-checked) -> metrics_out."""
    from ..decision.export import export_decision
    from ..decision.train import train_decision

    epochs = params.decision.epochs if params.camaware.epochs is None else params.camaware.epochs
    cfg = replace(params.decision, context=True, epochs=epochs)
    run = train_decision(cfg, samples, model_dir, crops, progress, crop=params.perturb.crop)
    exp = export_decision(params.export, model_dir, samples, onnx_out, None, model_dir / "export.json", crops)
    best = {k: run["best"][k] for k in ("epoch", "DirAcc", "FullAcc")}
    twin = twin_record(twin_run)
    record = {
        "model": MODEL_NAME,
        "context": list(CONTEXT_FEATURES),
        "epochs": epochs,
        "parameters": run["parameters"],
        "macs_per_sample": run["macs_per_sample"],
        "train": {"best": best, "seconds": run["seconds"], "samples": run["train"]},
        "image_only_twin": twin,
        "val_change": None if twin is None else {k: round(best[k] - twin[k], 2) for k in ("DirAcc", "FullAcc")},
        "export": {
            "parity": exp["parity"],
            "float": {k: exp["float"][k] for k in ("DirAcc", "FullAcc", "ms_per_sample")},
        },
        "note": "validation = the same held-out objects as the twin's (same decision.seed / val_fraction)",
    }
    atomic_write_json(metrics_out, record, indent=1)
    return record


__all__ = ["MODEL_NAME", "train_camaware", "twin_record"]

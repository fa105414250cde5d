"""Score the detector-box-trained decision CNN (stage `evaluate_detbox`; refineany3d.experiments.detbox)
with the project's two protocols, for that model alone:

* the closed set (experiments.closed_set.run_closed_set): the detector's test boxes refined, AP3D
  before / after with the paired image-bootstrap CI, per sub-dataset, DirAcc on the detector's boxes;
  also `gated:<model>` behind its per-sub-dataset val gate (stage calibrate_gate_detbox) when present;
* Refine3D (experiments.refine3d.evaluate_refine3d) on every split of refine3d.splits.

Same test files, seeds, bootstrap and splits as evaluate_closed_set / evaluate_refine3d, so its rows
compare with theirs; it is its own stage so that a new model is scored without re-running the other
refiners. The test split is scored once per trained model.

    python -m stages.evaluate_detbox --model models/decision_det.onnx --detections data/detections \
        --out data/detbox_eval --metrics metrics/detbox_eval.json
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

ROW_KEYS = (
    "backend",
    "stand_in",
    "after",
    "kitti_after",
    "delta",
    "delta_ci",
    "termination",
    "depth_after",
    "change",
    "iou_change",
    "shift",
)


def score_closed_set(
    params, specs: list[str], det_dir: Path, out: Path, progress: bool, keys=ROW_KEYS, gallery: int | None = None
) -> tuple[dict, dict[str, dict]]:
    """One run_closed_set of these backends only (the same test files and bootstrap as stage evaluate;
    gallery of specs[0]) -> (its record, {spec: the row's `keys`})."""
    from .closed_set import run_closed_set

    cfg = replace(params.experiments, backends=list(specs), optional=[], gallery_backend=specs[0])
    cfg = cfg if gallery is None else replace(cfg, gallery=gallery)
    r = run_closed_set(
        cfg, det_dir, out / "closed_set", out / "plots", None, progress, params.scene.n_boot, params.scene.seed
    )
    return r, {s: {k: r["backends"][s][k] for k in keys if k in r["backends"][s]} for s in specs}


def closed_set_rows(params, model: str, det_dir: Path, out: Path, progress: bool) -> dict:
    """{spec: closed-set row} of the model and, when its gate file exists (stage calibrate_gate_detbox),
    of `gated:<model>` (one run_closed_set), each with the detector's AP3D before."""
    from ..refine.backends.gated import gate_path

    specs = [model] + ([f"gated:{model}"] if gate_path(model).is_file() else [])
    r, rows = score_closed_set(params, specs, det_dir, out, progress)
    head = {"before": r["before"]["overall"], "depth_before": r["depth_before"]}
    rows = {s: {**head, **row} for s, row in rows.items()}
    rows[model]["gallery"] = r.get("gallery")
    return rows


def refine3d_rows(params, model: str, out: Path, progress: bool) -> dict:
    """{split: headline} of the model on every Refine3D split."""
    from .refine3d import evaluate_refine3d

    cfg = replace(params.refine3d, backends=[model], optional=[], backend_max_objects={})
    table = evaluate_refine3d(cfg, params.filter, params.perturb, out / "refine3d", out / "plots/refine3d", progress)
    (name,) = table
    return {"backend": name, "splits": table[name]}


def evaluate_detbox(params, model: str, det_dir: Path, out: Path, progress: bool = True) -> dict:
    """Closed set + Refine3D of one decision model -> the record (metrics/detbox_eval.json)."""
    rows = closed_set_rows(params, model, Path(det_dir), Path(out), progress)
    return {
        "model": model,
        "closed_set": rows[model],
        "closed_set_gated": rows.get(f"gated:{model}"),
        "refine3d": refine3d_rows(params, model, Path(out), progress),
        "note": "one trained seed; same test files, bootstrap and Refine3D splits as evaluate_closed_set / "
        "evaluate_refine3d",
    }


__all__ = ["evaluate_detbox"]

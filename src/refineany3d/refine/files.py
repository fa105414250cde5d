"""The `refine` stage (DESIGN.md: predictions, model -> data/refined/): the iterative loop
(T_max = 2, any decision backend) run over the pipeline's prediction files, each written back in
Omni3D results format with a Parquet trace (per object: the tokens and the depth of every step).
`retrain` trains on its refined auto-labels and `evaluate` scores its refined test auto-labels.

    python -m stages.refine        (dvc.yaml stage `refine`, between `autolabel` and `retrain`)

    from refineany3d.refine.files import refine_stage
    summary = refine_stage(params, test_files, train_files, "data/detections", "data/autolabels",
                           "data/kitti", "data/refined")

Three groups, each with its own backend:
* detections - the detector's predictions of each test file (stage `detect`:
  data/detections/<stem>.json) refined with `refine.model` -> <out>/detections/<stem>.json.
* autolabels - the auto-labeler's results of each train and test file (stage `autolabel`:
  <stem>_results.json) refined with `autolabel.refine_backend` -> <out>/autolabels/<stem>_results.json,
  and the label dataset with each 3D box replaced -> <out>/autolabels/<stem>.json (what `retrain`
  trains on).
* kitti - LiDAR boxes on real KITTI frames (Point-GNN, stage `convert_kitti`:
  data/kitti/<name>_pred.json) refined with each of `refine.kitti_backends`: a do-no-harm check.
  Those boxes are already accurate, so a refiner should mostly answer `<depth_ok>` at its first
  call (issue 12 asks >= 90 %); the share and the depth moves are reported per backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..actions import DIRECTION_TOKENS, Direction
from ..errors import DataError
from ..io.atomic import atomic_write_json
from ..io.omni3d import Omni3DDataset, load_omni3d, load_results, prediction_box, save_omni3d
from .predictions import refine_predictions

OK_TOKEN = DIRECTION_TOKENS[Direction.OK]
DO_NO_HARM_PCT = 90.0  # issue 12: share of already-accurate (LiDAR) boxes a refiner should leave alone


def backend_slug(spec: str) -> str:
    """A file-name-safe short name of a backend spec: gainhead:models/gain_head/seed0.json -> gainhead_seed0."""
    prefix, _, path = spec.rpartition(":")
    stem = Path(path).stem if path else spec
    return "_".join(s for s in (prefix, stem) if s).replace(".", "_").replace("-", "_")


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


def file_summary(s: dict) -> dict:
    """The per-file line of metrics/refine.json from refine_predictions' summary."""
    n = max(s["objects"], 1)
    return {
        "backend": s["backend"],
        "objects": s["objects"],
        "moved": s["moved"],
        "first_ok_pct": round(100.0 * s["first_tokens"].get(OK_TOKEN, 0) / n, 1),
        "mean_calls": round(s["mean_calls"], 3),
        "median_rel_move": s["median_rel_move"],
    }


def refine_file(
    pred: Path, gt: Path, image_root: Path, spec: str, out: Path, t_max: int, threads: int, chunk: int, viz=None
):
    """One prediction file -> out (results JSON) + out's _trace.parquet (+ before / after pictures
    per image in viz); returns its summary line."""
    trace = out.with_name(out.stem + "_trace.parquet")
    s = refine_predictions(pred, gt, image_root, spec, out, t_max, trace, viz, threads=threads, chunk=chunk)
    return file_summary(s)


def refine_detections(det_dir: Path, test_files: list[Path], image_root: Path, cfg, out_dir: Path) -> dict:
    """Each test file's detector predictions (det_dir/<stem>.json) refined with cfg.model."""
    out = {}
    for gt in test_files:
        pred = det_dir / gt.name
        if not pred.is_file():
            raise DataError(pred, None, f"no detector predictions for {gt.name} (stage detect writes them)")
        out[gt.stem] = refine_file(
            pred, gt, image_root, cfg.model, out_dir / gt.name, cfg.t_max, cfg.threads, cfg.chunk
        )
    return out


def refine_autolabels(al_dir: Path, files: list[Path], image_root: Path, backend: str, cfg, out_dir: Path) -> dict:
    """Each file's auto-labels (al_dir/<stem>_results.json) refined with backend; the refined
    label dataset (<stem>.json, the 3D boxes replaced) is written beside the results."""
    out = {}
    for gt in files:
        results, labels = al_dir / f"{gt.stem}_results.json", al_dir / gt.name
        for p in (results, labels):
            if not p.is_file():
                raise DataError(p, None, f"no auto-labels for {gt.name} (stage autolabel writes them)")
        refined_path = out_dir / f"{gt.stem}_results.json"
        line = refine_file(results, gt, image_root, backend, refined_path, cfg.t_max, cfg.threads, cfg.chunk)
        ds, info = refined_dataset(load_omni3d(labels), load_results(refined_path)[0])
        save_omni3d(ds, out_dir / gt.name)
        out[gt.stem] = {**line, **info}
    return out


def refine_kitti(kitti_dir: Path, roots: dict[str, str], names: list[str], cfg, out_dir: Path, pictures=None) -> dict:
    """The do-no-harm check: each KITTI root's LiDAR predictions refined with every kitti backend;
    with `pictures`, the before / after frames go to pictures/<root>__<backend>/."""
    out: dict[str, dict] = {}
    for name in names:
        pred, gt = kitti_dir / f"{name}_pred.json", kitti_dir / f"{name}.json"
        if not pred.is_file():
            raise DataError(pred, None, f"no converted predictions for kitti.results[{name!r}] (stage convert_kitti)")
        out[name] = {}
        for spec in cfg.kitti_backends:
            tag = f"{name}__{backend_slug(spec)}"
            viz = Path(pictures) / tag if pictures else None
            out[name][spec] = refine_file(
                pred, gt, Path(roots[name]), spec, out_dir / f"{tag}.json", cfg.t_max, cfg.threads, cfg.chunk, viz
            )
            out[name][spec]["pictures"] = tag if viz else None
    return out


def refine_stage(
    params, test: list[Path], train: list[Path], det_dir, al_dir, kitti_dir, out_dir, pictures=None
) -> dict:
    """All three groups (module docstring) -> the summary written as metrics/refine.json by the
    stage. test / train: the GT files (experiments.test, detector.train, globs expanded);
    pictures: a folder for the KITTI frames before / after (the report shows them)."""
    det_dir, al_dir, kitti_dir, out_dir = (Path(p) for p in (det_dir, al_dir, kitti_dir, out_dir))
    cfg, root = params.refine, Path(params.detector.image_root)
    return {
        "stage": "refine",
        "t_max": cfg.t_max,
        "detections": refine_detections(det_dir, test, root, cfg, out_dir / "detections"),
        "autolabels": refine_autolabels(
            al_dir, train + test, root, params.autolabel.refine_backend, cfg, out_dir / "autolabels"
        ),
        "kitti": refine_kitti(
            kitti_dir, params.kitti.roots, sorted(params.kitti.results), cfg, out_dir / "kitti", pictures
        ),
        "do_no_harm_target_pct": DO_NO_HARM_PCT,
    }


def write_summary(summary: dict, path: str | Path) -> Path:
    return atomic_write_json(path, summary, indent=1)


__all__ = [
    "backend_slug",
    "refine_autolabels",
    "refine_detections",
    "refine_kitti",
    "refine_stage",
    "refined_dataset",
    "write_summary",
]

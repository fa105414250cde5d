"""Closing the shift of paper App. A.2: decision-model training samples whose boxes carry the
detector's COUPLED errors, the target still the depth correction (stage `train_coupled`).

The depth-only samples (stage `perturb`) move a GT box along its ray; a detector's box is also
off in dimensions, orientation (yaw and tilt) and projected position, which changes how the
wireframe sits on the object. Here every sample of samples.parquet keeps its crop, its slot and
its depth d = d* + r s_obj, and additionally takes one residual vector of the detector, drawn
(seeded by the sample id) from the detector's own errors on the VALIDATION split of the same
sub-dataset (matched by ann_id, so the joint distribution of the errors is kept):
* dims'  = dims* x exp(log(dims_pred / dims_gt))
* R'     = the GT down axis turned by the detector's tilt error, allocentric yaw + its yaw error
* centre = back-projected at the SAME depth d through the GT projected centre shifted by the
           detector's offset error (projected centre difference, in units of the 2D box size)
* target = target_action(r'), r' = (d - d*) / s_obj' with s_obj' of the new box (the depth
           correction); `r`, `delta_z` and `slot` are rewritten to match, so the trainer's
           fresh draw of r in the sample's slot (decision.augment.resample_r) keeps the coupled
           box's dims / orientation / ray and the target's action.
`coupled.strength` scales every residual (0 = the depth-only samples); `coupled.dims / yaw /
lateral` switch the parts. A jittered box that ends behind the camera or degenerate keeps the
depth-only box (counted). The table has the samples.parquet schema, so the decision model's own
trainer (refineany3d.decision.train) and exporter train and export it unchanged.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from ..actions import target_action
from ..config import CoupledConfig
from ..detector.encoding import allocentric_yaw, rotation_from
from ..errors import DataError, GeometryError
from ..geometry.box import Box3D
from ..geometry.camera import Camera
from ..io.atomic import atomic_write_json
from ..io.omni3d import annotation_box, prediction_box
from ..render import CropTransform, wireframe_extent
from .common import TestSet, evaluated_only, matched_gt


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector a to unit vector b (Rodrigues)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def wrap_half_pi(a: np.ndarray) -> np.ndarray:
    """Angles mod pi into [-pi/2, pi/2) (a cuboid is the same after a half turn)."""
    return (np.asarray(a) + np.pi / 2) % np.pi - np.pi / 2


def projected_center(K: np.ndarray, c: np.ndarray) -> np.ndarray:
    uvw = K @ c
    return uvw[:2] / uvw[2]


def residual_of(pred: dict, gt: dict, K: np.ndarray) -> dict:
    """The detector's error on one object: log-dims ratio, yaw error (mod pi), tilt rotation,
    projected-centre offset in units of the GT box's projected size, depth error / s_obj."""
    p, g = prediction_box(pred), annotation_box(gt)
    x, y, w, h = (float(v) for v in pred["bbox"])
    size = np.array([max(w, 1.0), max(h, 1.0)])
    return {
        "dims": np.log(p.dims / g.dims),
        "yaw": float(wrap_half_pi(allocentric_yaw(p.R, p.center) - allocentric_yaw(g.R, g.center))),
        "tilt": rotation_between(g.R[:, 1], p.R[:, 1]),
        "offset": (projected_center(K, p.center) - projected_center(K, g.center)) / size,
        "r": (p.depth - g.depth) / p.s_obj,
    }


def detector_residuals(val: TestSet, preds: list[dict]) -> dict[str, list[dict]]:
    """Residuals of the matched val predictions of evaluated classes, per sub-dataset name."""
    out: dict[str, list[dict]] = {}
    for p, g in zip(preds, evaluated_only(preds, matched_gt(val, preds))):
        if g is None:
            continue
        k = val.owner[int(p["image_id"])]
        out.setdefault(val.name_of(k), []).append(residual_of(p, g, np.asarray(val.images[int(p["image_id"])]["K"])))
    return out


def residual_summary(res: dict[str, list[dict]]) -> dict:
    """Spread of the detector's errors per sub-dataset (the shift, in numbers)."""
    out = {}
    for name, rows in res.items():
        dims = np.array([r["dims"] for r in rows])
        yaw = np.degrees(np.abs([r["yaw"] for r in rows]))
        off = np.array([r["offset"] for r in rows])
        tilt = np.degrees([np.arccos(np.clip((np.trace(r["tilt"]) - 1) / 2, -1, 1)) for r in rows])
        rr = np.abs([r["r"] for r in rows])
        out[name] = {
            "n": len(rows),
            "dims_log_abs_median": round(float(np.median(np.abs(dims))), 4),
            "yaw_abs_err_deg_median": round(float(np.median(yaw)), 2),
            "tilt_err_deg_median": round(float(np.median(tilt)), 2),
            "offset_abs_median_box_units": round(float(np.median(np.abs(off))), 4),
            "depth_err_over_s_obj_median": round(float(np.median(rr)), 4),
            "depth_ok_share_pct": round(100 * float(np.mean(rr < 0.10)), 1),
        }
    return out


def jitter_box(box: Box3D, gt: Box3D, K: np.ndarray, res: dict, cfg: CoupledConfig) -> Box3D:
    """The sample box (GT at the sample's depth) with the detector's residual applied."""
    s = cfg.strength
    dims = gt.dims * np.exp(s * res["dims"]) if cfg.dims else gt.dims
    center = box.center
    if cfg.lateral:
        uv = projected_center(K, box.center) + s * res["offset"] * projected_size(gt, K)
        center = Camera(K, 1, 1).backproject(uv, box.depth)
    R = gt.R
    if cfg.yaw:
        down = rotation_power(res["tilt"], s) @ gt.R[:, 1]
        R = rotation_from(down, allocentric_yaw(gt.R, gt.center) + s * res["yaw"], center)
    return Box3D(center, dims, R)


def rotation_power(Q: np.ndarray, s: float) -> np.ndarray:
    """Q^s for a rotation (axis-angle scaled by s)."""
    angle = float(np.arccos(np.clip((np.trace(Q) - 1) / 2, -1, 1)))
    if angle < 1e-9 or s == 1.0:
        return Q if s == 1.0 else np.eye(3)
    axis = np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]]) / (2 * np.sin(angle))
    vx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = s * angle
    return np.eye(3) + np.sin(a) * vx + (1 - np.cos(a)) * vx @ vx


def projected_size(box: Box3D, K: np.ndarray) -> np.ndarray:
    """(w, h) pixels of the box's projected corners' envelope."""
    c = box.corners()
    uv = (c @ K.T)[:, :2] / np.maximum((c @ K.T)[:, 2:3], 1e-6)
    return np.maximum(uv.max(0) - uv.min(0), 1.0)


def slot_of(r: float) -> int:
    """The perturbation slot whose range holds r (so the trainer's fresh draw in the sample's slot,
    `augment.resample_r`, keeps its target): 6 for r = 0, 7 / 8 for the ok bands, else the
    slot of target_action(r) (slots 0-5 are the six actions in ALL_ACTIONS order)."""
    if r == 0.0:
        return 6
    if abs(r) < 0.10:
        return 7 if r > 0 else 8
    return target_action(r).index


def coupled_rows(table, residuals: dict[str, list[dict]], cfg: CoupledConfig, min_wire_px: float) -> tuple[dict, dict]:
    """New (center, dims, R, target) columns of every sample row, and counts."""
    cols = table.to_pydict()
    n = table.num_rows
    counts = {"samples": n, "jittered": 0, "kept_depth_only": 0, "no_residuals_for_dataset": 0, "target_changed": 0}
    for i in range(n):
        pool = residuals.get(cols["dataset"][i])
        if not pool:
            counts["no_residuals_for_dataset"] += 1
            continue
        rng = np.random.default_rng(
            np.random.SeedSequence([cfg.seed, int(cols["ann_id"][i]) % 2**63, int(cols["slot"][i])])
        )
        res = pool[int(rng.integers(len(pool)))]
        K = np.asarray(cols["K"][i], dtype=np.float64).reshape(3, 3)
        gt = Box3D(cols["gt_center_cam"][i], cols["dimensions"][i], np.asarray(cols["R_cam"][i]).reshape(3, 3))
        box = Box3D(cols["center_cam"][i], cols["dimensions"][i], gt.R)
        try:
            new = jitter_box(box, gt, K, res, cfg)
            t = CropTransform(cols["crop_x0"][i], cols["crop_y0"][i], cols["crop_scale"][i], cols["crop_size"][i])
            if new.is_behind() or max(wireframe_extent(t, new, K)) < min_wire_px:
                raise GeometryError("behind the camera or degenerate")
        except GeometryError:
            counts["kept_depth_only"] += 1
            continue
        r = (new.depth - float(cols["gt_depth"][i])) / new.s_obj
        action = target_action(r)
        counts["target_changed"] += int(action.tokens != cols["target_tokens"][i])
        cols["center_cam"][i], cols["dimensions"][i], cols["R_cam"][i] = (
            new.center.tolist(),
            new.dims.tolist(),
            new.R.reshape(9).tolist(),
        )
        cols["target_direction"][i], cols["target_magnitude"][i] = int(action.direction), int(action.magnitude)
        cols["target_tokens"][i], cols["depth"][i], cols["s_obj"][i] = action.tokens, new.depth, new.s_obj
        cols["r"][i], cols["delta_z"][i], cols["slot"][i] = r, r * new.s_obj, slot_of(r)
        counts["jittered"] += 1
    return cols, counts


def build_coupled_samples(
    samples: str | Path,
    val_files: list[Path],
    image_root: str | Path,
    val_det_dir: str | Path,
    out: str | Path,
    cfg: CoupledConfig,
    min_wire_px: float = 8.0,
) -> dict:
    """Write the coupled samples table (samples.parquet schema); returns counts + the residual summary."""
    import pyarrow as pa

    from .closed_set import load_predictions

    val = TestSet.load(val_files, image_root)
    residuals = detector_residuals(val, load_predictions(val, Path(val_det_dir)))
    if not residuals:
        raise DataError(val_det_dir, None, "no detector prediction on the val files matches a GT box")
    table = pq.read_table(samples)
    cols, counts = coupled_rows(table, residuals, cfg, min_wire_px)
    from ..curation.filter import write_parquet

    write_parquet(pa.Table.from_pydict(cols, schema=table.schema), out)
    return {"counts": counts, "residuals": residual_summary(residuals)}


def train_coupled(
    params,
    samples: Path,
    crops: Path,
    val_det_dir: Path,
    out_samples: Path,
    model_dir: Path,
    onnx_out: Path,
    metrics_out: Path,
    progress: bool = True,
) -> dict:
    """Coupled samples -> the decision model's trainer (decision params) -> ONNX export
    (export params, parity-checked); writes metrics_out and returns it."""
    from ..decision.export import export_decision
    from ..decision.train import train_decision
    from ..detector.train import expand_globs

    built = build_coupled_samples(
        samples,
        expand_globs(params.detector.val),
        params.detector.image_root,
        val_det_dir,
        out_samples,
        params.coupled,
        params.perturb.min_wireframe_px,
    )
    dcfg = params.decision if params.coupled.epochs is None else replace(params.decision, epochs=params.coupled.epochs)
    run = train_decision(dcfg, out_samples, model_dir, crops, progress, crop=params.perturb.crop)
    exp = export_decision(params.export, model_dir, out_samples, onnx_out, None, model_dir / "export.json", crops)
    record = {
        "model": "decision-cnn (coupled perturbations)",
        "samples": built["counts"],
        "detector_residuals_val": built["residuals"],
        "coupled": vars(params.coupled),
        "train": {"best": {k: run["best"][k] for k in ("epoch", "DirAcc", "FullAcc")}, "seconds": run["seconds"]},
        "export": {"parity": exp["parity"], "float": {k: exp["float"][k] for k in ("DirAcc", "FullAcc")}},
    }
    atomic_write_json(metrics_out, record, indent=1)
    return record


__all__ = [
    "build_coupled_samples",
    "detector_residuals",
    "jitter_box",
    "residual_summary",
    "rotation_between",
    "train_coupled",
]

"""What the benchmark shows about itself: IoU(tight, proj) and the bias of geometric depth fitting.

`iou_tight_proj` summarises IoU(bbox2D_tight, bbox2D_proj) over *clean* objects (visibility 1,
truncation 0): for a plain cuboid it is close to 1 (only the pixel-centre convention of the
tight box separates them), for composites it is lower, exactly as in real data.

`fit_depth` is the paper's geometric projection-fitting baseline (appendix): a 1-D search along
the GT box's camera ray for the depth whose projected-cuboid envelope has the highest IoU with
the tight 2D box, with GT dimensions and rotation. Fitting the GT *projected* envelope recovers
the GT depth (sanity check, tests); fitting the tight box of a composite does not, and the
relative error it makes is the bias the benchmark exhibits.
"""

from __future__ import annotations

import numpy as np

from ..geometry.box import Box3D
from ..geometry.iou import iou_2d
from ..io.omni3d import Omni3DDataset, annotation_box
from .catalog import BY_NAME

FIT_GRID = np.exp(np.linspace(-0.5, 0.5, 401))  # depth factors searched (about 0.25 % steps)


def is_clean(ann: dict) -> bool:
    """Fully visible, not truncated, with a tight box."""
    return ann["visibility"] >= 1.0 and ann["truncation"] <= 0.0 and ann["bbox2D_tight"][0] >= 0


def envelopes_along_ray(box: Box3D, K: np.ndarray, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projected-cuboid envelopes (F, 4) of the box moved along its ray to depth d * f, and which
    are valid (every corner in front of the camera)."""
    c = box.corners() - box.center  # (8, 3) offsets, unchanged by the ray move
    pts = box.center[None, None, :] * factors[:, None, None] + c[None]  # (F, 8, 3)
    valid = pts[..., 2].min(axis=1) > 1e-3
    z = np.where(pts[..., 2:3] > 1e-3, pts[..., 2:3], 1.0)
    uv = (pts @ K.T)[..., :2] / z  # (F, 8, 2)
    return np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1), valid


def fit_depth(box: Box3D, K: np.ndarray, target_xyxy: np.ndarray, factors: np.ndarray = FIT_GRID) -> float:
    """Depth along the ray maximising IoU(target, projected envelope) (the geometric baseline)."""
    env, valid = envelopes_along_ray(box, np.asarray(K, dtype=np.float64), factors)
    iou = iou_2d(env, np.asarray(target_xyxy, dtype=np.float64)[None])[:, 0]
    iou = np.where(valid, iou, -1.0)
    return float(box.depth * factors[int(np.argmax(iou))])


def quantiles(x: list[float]) -> dict:
    """n, mean, min, p05, p25, median, p75, max (4 decimals); {"n": 0} when empty."""
    if not x:
        return {"n": 0}
    a = np.asarray(x, dtype=np.float64)
    q = np.quantile(a, [0.0, 0.05, 0.25, 0.5, 0.75, 1.0])
    return {
        "n": int(a.size),
        "mean": round(float(a.mean()), 4),
        "min": round(float(q[0]), 4),
        "p05": round(float(q[1]), 4),
        "p25": round(float(q[2]), 4),
        "median": round(float(q[3]), 4),
        "p75": round(float(q[4]), 4),
        "max": round(float(q[5]), 4),
    }


def clean_objects(ds: Omni3DDataset):
    """(annotation, image K) of the clean objects of a dataset."""
    K = {im["id"]: np.asarray(im["K"], dtype=np.float64) for im in ds.images}
    return [(a, K[a["image_id"]]) for a in ds.annotations if is_clean(a)]


def iou_tight_proj(objs) -> dict:
    """IoU(tight, proj) quantiles over box-like rigid objects, all rigid ones, all, and per category."""
    ious: dict[str, list[float]] = {}
    for ann, _ in objs:
        iou = float(iou_2d(np.asarray([ann["bbox2D_tight"]]), np.asarray([ann["bbox2D_proj"]]))[0, 0])
        ious.setdefault(ann["category_name"], []).append(iou)

    def pool(keep) -> list[float]:
        return [v for name, vals in ious.items() if keep(BY_NAME[name]) for v in vals]

    return {
        "boxy": quantiles(pool(lambda c: c.boxy)),
        "rigid": quantiles(pool(lambda c: c.rigid)),
        "all": quantiles(pool(lambda c: True)),
        "per_category": {k: quantiles(v) for k, v in sorted(ious.items())},
    }


def fitting_bias(objs, max_objects: int = 400) -> dict:
    """Relative depth error (d_fit - d) / d of the geometric baseline on (the first max_objects)
    clean objects: over all of them and over the box-like ones."""
    errs, boxy = [], []
    for a, K in objs[:max_objects]:
        e = (fit_depth(annotation_box(a), K, a["bbox2D_tight"]) - a["center_cam"][2]) / a["center_cam"][2]
        errs.append(e)
        if BY_NAME[a["category_name"]].boxy:
            boxy.append(e)
    out = {"all": quantiles(errs), "boxy": quantiles(boxy)}
    for key, vals in (("all", errs), ("boxy", boxy)):
        if vals:
            out[key]["abs_gt_5pct"] = round(float(np.mean(np.abs(vals) > 0.05)), 4)
    return out


def dataset_stats(datasets: dict[str, Omni3DDataset]) -> dict:
    """Per test file: IoU(tight, proj) distribution and geometric-fit bias; per file: counts."""
    out = {"files": {}, "iou_tight_proj": {}, "geometric_fit_rel_depth_error": {}}
    for name, ds in datasets.items():
        cats: dict[str, int] = {}
        for a in ds.annotations:
            cats[a["category_name"]] = cats.get(a["category_name"], 0) + 1
        out["files"][name] = {"images": len(ds.images), "annotations": len(ds.annotations), "categories": cats}
        if name.endswith("_test"):
            objs = clean_objects(ds)
            out["iou_tight_proj"][name] = iou_tight_proj(objs)
            out["geometric_fit_rel_depth_error"][name] = fitting_bias(objs)
    return out

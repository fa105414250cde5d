"""The `autolabel` stage: lift every GT 2D box of the input dataset files to a 3D pseudo-label.

    from refineany3d.autolabel.run import autolabel_files
    summary = autolabel_files(cfg, files, "data/omni3d", "data/autolabels")

For each input `<Name>_<split>.json` it writes, in the output folder,
* `<Name>_<split>.json`          an Omni3D DATASET JSON (same info / images / categories): one
  annotation per lifted 2D box, with the label's 3D box (center_cam, dimensions, R_cam,
  bbox3D_cam, depth) and the 2D fields the labeler was given (bbox2D_tight/proj/trunc,
  truncation, visibility, ids) - usable as training labels (the `retrain` stage);
* `<Name>_<split>_results.json`  the same boxes as an Omni3D RESULTS JSON (score = the lift's
  confidence 1 / (1 + relative IQR of the depth region), `ann_id`) - for AP3D of the labels;
and `summary.json`: per file the counts (in = lifted + rejected, with the reasons), the depth
maps' degradation scales, and the label quality against GT (median |z - z*| / z*).
Annotations of ignored classes (dontcare) are not lifted and are counted.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..config import AutolabelConfig
from ..detector.data import annotation_box2d, clip_to_image, usable_box
from ..detector.encoding import Priors, fit_priors
from ..errors import DataError
from ..io.atomic import atomic_write_json
from ..io.omni3d import Omni3DDataset, annotation_box, load_omni3d, make_prediction, save_omni3d, save_results
from .depth import degrade_depth, depth_path_of, image_rng, read_depth
from .lift import Lifted, fit_down, lift_box

IGNORE = ("dontcare",)
MIN_BOX_PX = 2.0
LABELER = "autolabel-depth-lift"


def load_priors(cfg: AutolabelConfig, prior_files: list[Path]) -> Priors:
    """Category median dims from the prior files (or the priors_file table)."""
    if cfg.priors_file:
        table = json.loads(Path(cfg.priors_file).read_text())
        names = sorted(table)
        dims = np.array([table[n] for n in names], dtype=np.float64).reshape(-1, 3)
        return Priors(names, dims, np.median(dims, axis=0))
    names, dims = [], []
    for path in prior_files:
        for ann in load_omni3d(path).annotations:
            box = annotation_box(ann)
            if box is not None and ann["category_name"] not in IGNORE:
                names.append(ann["category_name"])
                dims.append(box.dims)
    if not dims:
        raise DataError(", ".join(map(str, prior_files)), None, "no 3D annotations to take size priors from")
    return fit_priors(names, np.array(dims))


def image_depth(image: dict, image_root: Path, cfg: AutolabelConfig) -> tuple[np.ndarray, float]:
    """The depth map the labeler uses for an image, and its global degradation scale (1 for files)."""
    shape = (int(image["height"]), int(image["width"]))
    depth = read_depth(depth_path_of(image, image_root, cfg.depth_dir), cfg.depth_png_scale, shape)
    if cfg.depth_source == "files":
        return depth, 1.0
    return degrade_depth(depth, image_rng(cfg.degrade.seed, int(image["id"])), cfg.degrade)


def label_annotation(ann: dict, lifted: Lifted, box2d: np.ndarray) -> dict:
    """The pseudo-label: the GT record's ids and 2D fields, the lifted 3D box."""
    keep = (
        "id",
        "image_id",
        "dataset_id",
        "category_id",
        "category_name",
        "bbox2D_tight",
        "bbox2D_proj",
        "bbox2D_trunc",
        "truncation",
        "visibility",
    )
    out = {k: ann[k] for k in keep if k in ann}
    out.update(
        valid3D=True,
        behind_camera=False,
        **lifted.box.to_json(),
        depth=lifted.box.depth,
        autolabel={
            "labeler": LABELER,
            "surface_depth": lifted.surface_depth,
            "offset": lifted.offset,
            "score": lifted.score,
            "pixels": lifted.n_pixels,
            "box2d": [float(v) for v in box2d],
        },
    )
    return out


def label_image(
    ds: Omni3DDataset, image: dict, anns: list[dict], image_root: Path, cfg: AutolabelConfig, priors: Priors
) -> tuple[list[dict], list[dict], float]:
    """(labels, rejects, degradation scale) of one image."""
    labels, rejects, todo = [], [], []
    for ann in anns:
        b = annotation_box2d(ann, cfg.box2d_field)
        why = (
            f"ignored category {ann['category_name']!r}"
            if ann["category_name"] in IGNORE
            else usable_box(b, image, MIN_BOX_PX)
        )
        (
            rejects.append({"record": f"annotation {ann['id']}", "reason": why})
            if why
            else todo.append((ann, clip_to_image(b, image)))
        )
    if not todo:
        return labels, rejects, 1.0
    depth, scale = image_depth(image, image_root, cfg)
    camera = ds.camera(image)
    down = fit_down(depth, camera, image_rng(cfg.degrade.seed + 1, int(image["id"])))
    for ann, b in todo:
        prior = priors.of(np.array([priors.index(ann["category_name"])]))[0]
        lifted = lift_box(
            depth,
            camera,
            b,
            prior,
            down,
            cfg.inner_fraction,
            cfg.surface_percentile,
            cfg.yaw_steps,
            cfg.yaw == "fit",
            cfg.dims == "fit",
        )
        if lifted is None:
            rejects.append(
                {"record": f"annotation {ann['id']}", "reason": "no valid depth in the box's central region"}
            )
            continue
        labels.append(label_annotation(ann, lifted, b))
    return labels, rejects, scale


def quality(labels: list[dict], gt: dict[int, dict]) -> dict:
    """Label depth error against GT (annotations with a valid 3D box): median / mean |z - z*| / z*."""
    errs = []
    for lab in labels:
        box = annotation_box(gt[lab["id"]])
        if box is not None and box.depth > 0:
            errs.append(abs(lab["depth"] - box.depth) / box.depth)
    e = np.array(errs)
    return {
        "n": int(len(e)),
        "depth_rel_err_median": round(float(np.median(e)), 4) if len(e) else None,
        "depth_rel_err_mean": round(float(np.mean(e)), 4) if len(e) else None,
    }


def write_outputs(ds: Omni3DDataset, labels: list[dict], out_dir: Path, name: str) -> None:
    out = Omni3DDataset(dict(ds.info, autolabel=LABELER), ds.images, ds.categories, labels, dict(ds.extra))
    save_omni3d(out, out_dir / f"{name}.json")
    preds = [
        make_prediction(
            l["image_id"],
            l["category_id"],
            l["category_name"],
            annotation_box(l),
            l["autolabel"]["score"],
            np.asarray(l["autolabel"]["box2d"]),
            ann_id=l["id"],
            detector=LABELER,
        )
        for l in labels
    ]
    save_results(preds, out_dir / f"{name}_results.json")


def autolabel_file(
    path: Path, image_root: Path, out_dir: Path, cfg: AutolabelConfig, priors: Priors, progress: bool
) -> dict:
    ds = load_omni3d(path)
    by_image = ds.annotations_by_image()
    labels, rejects, scales = [], [], []
    for image in tqdm(ds.images, desc=f"autolabel {path.stem}", unit="img", disable=not progress, leave=False):
        lab, rej, scale = label_image(ds, image, by_image.get(int(image["id"]), []), image_root, cfg, priors)
        labels += lab
        rejects += rej
        scales.append(scale)
    write_outputs(ds, labels, out_dir, path.stem)
    reasons: dict[str, int] = {}
    for r in rejects:
        key = "2D box too small" if " px" in r["reason"] else r["reason"]
        reasons[key] = reasons.get(key, 0) + 1
    return {
        "annotations": len(ds.annotations),
        "labels": len(labels),
        "rejects": len(rejects),
        "reject_reasons": reasons,
        "reject_examples": rejects[:5],
        "depth_scale": {
            "mean": round(float(np.mean(scales)), 4) if scales else None,
            "std": round(float(np.std(scales)), 4) if scales else None,
        },
        "quality": quality(labels, {int(a["id"]): a for a in ds.annotations}),
    }


def autolabel_files(
    cfg: AutolabelConfig,
    files: list[Path],
    prior_files: list[Path],
    image_root: str | Path,
    out_dir: str | Path,
    progress: bool = True,
) -> dict:
    """Label every file; writes the outputs and summary.json; returns the summary."""
    image_root, out_dir = Path(image_root), Path(out_dir)
    priors = load_priors(cfg, prior_files)
    summary = {
        "labeler": LABELER,
        "depth_source": cfg.depth_source,
        "files": {},
        "priors": {n: [round(float(v), 4) for v in d] for n, d in zip(priors.names, priors.dims)},
        "note": "size priors = per-category median dims of the prior files: a stand-in for "
        "LabelAny3D's world-knowledge size priors",
    }
    for path in tqdm(files, desc="autolabel", unit="file", disable=not progress):
        summary["files"][path.stem] = autolabel_file(path, image_root, out_dir, cfg, priors, progress)
        f = summary["files"][path.stem]
        if f["labels"] + f["rejects"] != f["annotations"]:
            raise RuntimeError(
                f"{path}: {f['annotations']} annotations in but {f['labels']} labels + {f['rejects']} rejects"
            )
    summary["labels"] = sum(f["labels"] for f in summary["files"].values())
    summary["rejects"] = sum(f["rejects"] for f in summary["files"].values())
    atomic_write_json(out_dir / "summary.json", summary, indent=1)
    return summary


__all__ = ["LABELER", "autolabel_file", "autolabel_files", "load_priors"]

"""Shared machinery of the downstream experiments (refineany3d.experiments; `evaluate` stage).

* `TestSet`: the GT test files (one per sub-dataset), their images and annotations by id.
* `ap3d(test, preds)`: Omni3D AP3D (refineany3d.eval.omni3d, the official protocol) overall,
  per sub-dataset, per pooled group and per category, compacted for the metrics files.
* `kitti_ap(test, name, preds, workdir)`: KITTI R40 / R11 AP of one sub-dataset's predictions
  after `convert to-kitti` (refineany3d.io.export_kitti) of both GT and predictions.
* `refine_all(test, preds, decider, ...)`: the refinement loop over predictions, image by image
  in chunks (refine.loop.refine_images: a crop is built as its object enters a chunk and
  released after it); forced_steps = K gives the convergence sweep (depths of every step kept).
* `matched_gt(test, preds)`: the GT annotation of each prediction (its `ann_id`, i.e. the GT 2D
  box it was made from; otherwise greedy 3D IoU matching at a threshold, as the paper's oracle).
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry.box import Box3D
from ..io.omni3d import Omni3DDataset, annotation_box, load_omni3d, prediction_box
from ..refine.loop import RefineResult, refine_images


@dataclass
class TestSet:
    """GT test files and lookups."""

    files: list[Path]
    image_root: Path
    datasets: list[Omni3DDataset] = field(default_factory=list)
    images: dict[int, dict] = field(default_factory=dict)  # image id -> image record
    owner: dict[int, int] = field(default_factory=dict)  # image id -> index into datasets
    anns: dict[int, dict] = field(default_factory=dict)  # annotation id -> annotation

    @classmethod
    def load(cls, files: Sequence[Path], image_root: str | Path) -> TestSet:
        ts = cls([Path(f) for f in files], Path(image_root))
        for k, f in enumerate(ts.files):
            ds = load_omni3d(f)
            ts.datasets.append(ds)
            for im in ds.images:
                ts.images[int(im["id"])] = im
                ts.owner[int(im["id"])] = k
            ts.anns.update({int(a["id"]): a for a in ds.annotations})
        return ts

    def name_of(self, k: int) -> str:
        return str(self.datasets[k].info.get("name", self.files[k].stem))

    def camera(self, image_id: int):
        return self.datasets[self.owner[image_id]].camera(self.images[image_id])


# ---------------------------------------------------------------- AP3D


SUMMARY_KEYS = ("AP3D", "AP3D@15", "AP3D@25", "AP3D@50", "AP3D-N", "AP3D-M", "AP3D-F")


def _round(x):
    return None if x is None else round(float(x), 2)


def ap3d(test: TestSet, preds: list[dict], groups: dict[str, list[str]] | None = None) -> dict:
    """Omni3D AP3D of predictions on the test files: overall (pooled), per sub-dataset (by
    info.name), groups, per category."""
    from ..eval.omni3d import evaluate_omni3d
    from ..eval.omni3d_rules import Omni3DEvalParams

    params = Omni3DEvalParams(groups={k: tuple(v) for k, v in (groups or {}).items()})
    res = evaluate_omni3d(test.datasets, preds, params, "<predictions>")
    per_dataset = {}
    for k, ds in enumerate(test.datasets):
        row = res["per_dataset"][f"{ds.info.get('name')}_{ds.info.get('split')}"]
        per_dataset[test.name_of(k)] = {key: _round(row[key]) for key in SUMMARY_KEYS}
    return {
        "overall": {k: _round(res["overall"][k]) for k in SUMMARY_KEYS},
        "per_dataset": per_dataset,
        "groups": {k: _round(v) for k, v in res["groups"].items()},
        "per_category": {k: _round(v) for k, v in res["per_category"].items()},
        "n_predictions": len(preds),
    }


def kitti_ap(
    test: TestSet, name: str, preds: list[dict], workdir: Path | None = None, overlaps: str = "strict"
) -> dict | None:
    """KITTI AP (3d / bev / bbox at R40, 3d at R11) of the predictions on sub-dataset `name`,
    through `convert to-kitti` label / result folders; overlaps strict (official: Car 0.7,
    Pedestrian / Cyclist 0.5) or loose (0.5 / 0.25); None when that sub-dataset is absent."""
    from ..eval.kitti import KittiEvalParams, evaluate_kitti_folders
    from ..io.atomic import atomic_write_json
    from ..io.export_kitti import write_kitti_folder

    ks = [k for k in range(len(test.datasets)) if test.name_of(k) == name]
    if not ks:
        return None
    ids = {int(im["id"]) for im in test.datasets[ks[0]].images}
    if workdir is not None:
        Path(workdir).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp = Path(tmp)
        ds = test.datasets[ks[0]]
        gt = {**ds.to_json(), "annotations": [{**a, "kitti_type": kitti_type(a)} for a in ds.annotations]}
        atomic_write_json(tmp / "gt.json", gt)
        atomic_write_json(
            tmp / "pred.json", [{**p, "kitti_type": kitti_type(p)} for p in preds if int(p["image_id"]) in ids]
        )
        write_kitti_folder(tmp / "gt.json", tmp / "label_2")
        write_kitti_folder(tmp / "gt.json", tmp / "results", tmp / "pred.json")
        present = {
            ln.split(" ", 1)[0] for f in (tmp / "label_2").glob("*.txt") for ln in f.read_text().splitlines() if ln
        }
        classes = tuple(c for c in ("Car", "Pedestrian", "Cyclist") if c in present)
        if not classes:
            return {}
        result, _ = evaluate_kitti_folders(
            tmp / "label_2",
            tmp / "results",
            None,
            None,
            KittiEvalParams(classes=classes, overlap_set=overlaps),
            "empty",
        )
    keep = ("3d_R40", "bev_R40", "bbox_R40", "3d_R11")
    return {c: {k: {d: _round(v) for d, v in r[k].items()} for k in keep if k in r} for c, r in result.items()}


def kitti_type(record: dict) -> str:
    """KITTI type token of a record: the KITTI name of the class, else its name without spaces
    (a label_2 row is split on whitespace, so "traffic cone" must become "Traffic_cone")."""
    from ..io.convert import OMNI3D_TO_KITTI

    if record.get("kitti_type"):
        return str(record["kitti_type"])
    name = str(record.get("category_name", ""))
    return OMNI3D_TO_KITTI.get(name, name.capitalize().replace(" ", "_") or str(record.get("category_id")))


# ---------------------------------------------------------------- matching


def matched_gt(test: TestSet, preds: list[dict], iou_threshold: float = 0.5) -> list[dict | None]:
    """The GT annotation of each prediction: by its `ann_id` when it has one (>= 0), else greedy
    by score over same-class GT of its image with 3D IoU >= iou_threshold (one prediction per GT)."""
    out: list[dict | None] = [None] * len(preds)
    pending: dict[int, list[int]] = {}
    for i, p in enumerate(preds):
        a = test.anns.get(int(p.get("ann_id", -1)))
        if int(p.get("ann_id", -1)) >= 0:
            out[i] = a if a is not None and annotation_box(a) is not None else None
        else:
            pending.setdefault(int(p["image_id"]), []).append(i)
    for image_id, idx in pending.items():
        greedy_match(test, preds, image_id, idx, iou_threshold, out)
    return out


def evaluated_only(preds: list[dict], gts: list[dict | None]) -> list[dict | None]:
    """The matches of predictions whose class is an evaluated Omni3D class (the 50 of AP3D), None
    for the others (e.g. the synthetic sets' novel classes), so every per-object statistic is
    over the same objects the AP3D counts."""
    from ..categories import OMNI3D_50_NAMES

    names = set(OMNI3D_50_NAMES)
    return [g if g is not None and p.get("category_name") in names else None for p, g in zip(preds, gts)]


def greedy_match(test: TestSet, preds: list[dict], image_id: int, idx: list[int], thr: float, out: list) -> None:
    from ..geometry.iou import box3d_iou

    gts = [
        a
        for a in test.datasets[test.owner[image_id]].annotations
        if int(a["image_id"]) == image_id and annotation_box(a) is not None
    ]
    if not gts:
        return
    used = set()
    G = np.array([annotation_box(a).corners() for a in gts])  # (G, 8, 3)
    for i in sorted(idx, key=lambda j: -float(preds[j]["score"])):
        iou = box3d_iou(prediction_box(preds[i]).corners()[None], G)[0]  # (G,)
        for g in np.argsort(-iou):
            if iou[g] < thr:
                break
            if g not in used and gts[g]["category_name"] == preds[i].get("category_name"):
                used.add(int(g))
                out[i] = gts[g]
                break


# ---------------------------------------------------------------- refinement


def refine_all(
    test: TestSet,
    preds: list[dict],
    decider,
    t_max: int = 2,
    forced_steps: int | None = None,
    chunk: int = 256,
    progress: bool = False,
) -> list[RefineResult]:
    """Refine every prediction (same order), image by image, `chunk` objects per batched loop."""
    from tqdm import tqdm

    from ..imagefile import read_rgb
    from ..refine.predictions import objects_of_image
    from ..render import crop_of

    by_image: dict[int, list[tuple[int, dict]]] = {}
    for i, p in enumerate(preds):
        if int(p["image_id"]) not in test.images:
            raise DataError("<predictions>", f"prediction[{i}]", f"image {p['image_id']} is not in the test files")
        by_image.setdefault(int(p["image_id"]), []).append((i, p))
    records = [f"prediction[{i}]" for i in range(len(preds))]

    def images():
        for image_id, group in by_image.items():
            image = test.images[image_id]
            rgb = read_rgb(test.image_root / image["file_path"])
            objs = objects_of_image(
                image,
                rgb,
                test.camera(image_id),
                group,
                records,
                "<predictions>",
                test.name_of(test.owner[image_id]),
                crop_of(decider),
            )
            yield rgb, [(i, o) for (i, _), o in zip(group, objs)]

    bar = tqdm(total=len(preds), desc=f"refine [{decider.name}]", unit="obj", disable=not progress, leave=False)
    results = refine_images(images(), decider, len(preds), t_max, forced_steps, chunk, bar)
    bar.close()
    return results


def never_move_unless_val_gain(
    val: TestSet, preds: list[dict], after: list[dict], chosen: dict, datasets: dict, n_boot: int, seed: int
) -> None:
    """The val check of every calibrated refiner: the paired image-bootstrap CI of the val gain of
    each chosen dataset goes into chosen[name]["val_delta_ci"]; where its lower bound is below 0
    (or undefined) that dataset's model (datasets[name], anything with a `margin`) never moves."""
    from ..eval.bootstrap import paired_bootstrap
    from ..refine.fusion import NEVER

    names = [val.name_of(k) for k in range(len(val.datasets))]
    ci = paired_bootstrap(val.datasets, preds, after, n_boot, seed, names=names)
    for name, c in chosen.items():
        c["val_delta_ci"] = ci.get(name)
        if (ci.get(name) or {}).get("lo") is None or ci[name]["lo"] < 0:
            datasets[name].margin = NEVER
            c["never_move"] = "val bootstrap lower bound of dAP3D < 0"


def with_box(pred: dict, box: Box3D, **extra) -> dict:
    """The prediction with its 3D box replaced (center_cam, dimensions, pose, bbox3D, depth)."""
    out = dict(pred)
    out.update(
        center_cam=box.center.tolist(),
        dimensions=box.dims.tolist(),
        pose=box.R.tolist(),
        bbox3D=box.corners().tolist(),
        depth=box.depth,
        **extra,
    )
    out.pop("R_cam", None)
    return out


def refined_predictions(
    preds: list[dict], results: list[RefineResult], backend: str, step: int | None = None
) -> list[dict]:
    """Predictions moved to their refined depth (or the depth after `step` steps of a forced run)."""
    out = []
    for p, r in zip(preds, results):
        box = prediction_box(p)
        d = r.box.depth if step is None else r.depths[min(step, len(r.depths) - 1)]
        out.append(
            with_box(
                p,
                box.with_depth(d),
                refine={
                    "backend": backend,
                    "depth_in": r.depths[0],
                    "tokens": r.tokens if step is None else r.tokens[:step],
                },
            )
        )
    return out


def read_json(path: str | Path):
    return json.loads(Path(path).read_text())


__all__ = [
    "SUMMARY_KEYS",
    "TestSet",
    "ap3d",
    "evaluated_only",
    "greedy_match",
    "kitti_ap",
    "matched_gt",
    "read_json",
    "refine_all",
    "refined_predictions",
    "with_box",
]

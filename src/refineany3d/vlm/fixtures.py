"""Small samples.parquet / cot.parquet / crops in the data contract's format, for tests and benchmarks.

Not a data source for any reported result: the pipeline trains on the `perturb` and `cot`
stages' outputs. Each fixture object is a box seen by a 336 x 336 camera whose crop shows the
object's true silhouette (its GT cuboid's faces filled in a colour over a noisy background), so a
sample's wireframe (the perturbed box, drawn by the shared render function) really is too
small / too large / right against the object. Nine samples per object, one per slot
(refineany3d.actions.SLOTS), and a short templated CoT per sample ending in the canonical
Action line, as the cot stage writes it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..actions import SLOTS, Direction, action_line, sample_ratio
from ..geometry.box import Box3D, rotation_y
from ..render import CropTransform

FIXTURE_K = np.array([[320.0, 0.0, 168.0], [0.0, 320.0, 168.0], [0.0, 0.0, 1.0]])
CATEGORIES = {"car": (1.8, 1.5, 4.2), "chair": (0.5, 0.9, 0.5), "table": (1.2, 0.75, 0.8), "bin": (0.5, 0.8, 0.5)}
COLOURS = {"red": (200, 40, 40), "blue": (40, 60, 200), "yellow": (220, 200, 40), "white": (230, 230, 230)}
FACES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (0, 3, 7, 4), (1, 2, 6, 5))


def fixture_object(rng: np.random.Generator, category: str) -> Box3D:
    """A GT box placed so it fills a fair part of the 336 crop."""
    w, h, l = CATEGORIES[category]
    s = (w + h + l) / 3.0
    depth = float(rng.uniform(4.0, 7.0)) * s
    return Box3D(
        [float(rng.uniform(-0.1, 0.1)) * depth, float(rng.uniform(-0.05, 0.05)) * depth, depth],
        [w, h, l],
        rotation_y(float(rng.uniform(-np.pi, np.pi))),
    )


def silhouette_crop(box: Box3D, colour: tuple[int, int, int], rng: np.random.Generator) -> np.ndarray:
    """(336, 336, 3) RGB: noisy background + the box's projected faces filled (the object)."""
    img = rng.integers(60, 110, size=(336, 336, 3), dtype=np.uint8)
    uv = box.corners() @ FIXTURE_K.T  # (8, 3)
    uv = (uv[:, :2] / uv[:, 2:3]).round().astype(np.int32)  # (8, 2)
    for face in FACES:
        shade = 0.7 + 0.3 * rng.random()
        cv2.fillConvexPoly(img, uv[list(face)], tuple(int(c * shade) for c in colour), cv2.LINE_AA)
    return img


def fixture_cot(category: str, colour: str, action) -> str:
    """A four-step-shaped CoT (identify / evidence / decision), as the cot stage's template stand-in."""
    d = action.direction
    if d is Direction.OK:
        evidence, decision = "The wireframe matches the outline well.", "The depth is right: no correction is needed."
    elif d is Direction.CLOSER:
        evidence = f"The wireframe is smaller than the {category}'s outline."
        decision = f"The box is too far, requiring a closer correction by a {action.magnitude.name.lower()} step."
    else:
        evidence = f"The wireframe is larger than the {category}."
        decision = f"The box is too close, requiring a farther correction by a {action.magnitude.name.lower()} step."
    return f"A {colour} {category} in the centre of the image. {evidence} {decision}"


def write_fixture(root: str | Path, n_objects: int = 4, seed: int = 0, val_objects: int = 0) -> dict[str, Path]:
    """Write root/crops/00000/*.jpg, root/samples.parquet, root/cot.parquet; returns the paths."""
    root = Path(root)
    crops = root / "crops"
    (crops / "00000").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    samples, cots = [], []
    for ann in range(n_objects + val_objects):
        category = list(CATEGORIES)[ann % len(CATEGORIES)]
        colour = list(COLOURS)[int(rng.integers(len(COLOURS)))]
        gt = fixture_object(rng, category)
        crop_rel = f"00000/{ann}.jpg"
        cv2.imwrite(str(crops / crop_rel), cv2.cvtColor(silhouette_crop(gt, COLOURS[colour], rng), cv2.COLOR_RGB2BGR))
        split = "train" if ann < n_objects else "val"
        for slot in SLOTS:
            r = sample_ratio(slot, rng)
            row = sample_row(ann, slot, r, gt, crop_rel, category, split)
            samples.append(row)
            text = fixture_cot(category, colour, slot.action)
            cots.append(
                {
                    "sample_id": row["sample_id"],
                    "framing": "size",
                    "cot_text": text,
                    "action_line": action_line(slot.action),
                    "target_text": text + "\n" + action_line(slot.action),
                }
            )
    paths = {"samples": root / "samples.parquet", "cot": root / "cot.parquet", "crops": crops}
    pq.write_table(pa.Table.from_pylist(samples), paths["samples"])
    pq.write_table(pa.Table.from_pylist(cots), paths["cot"])
    return paths


def write_sight_fixture(
    root: str | Path, n_train: int, n_test: int, seed: int = 0, factor: tuple[float, float] = (1.5, 2.0)
) -> dict[str, Path]:
    """A purely visual two-class rule for the "can it see" test: each object's wireframe is drawn
    with its depth x f (too far: the wireframe is smaller than the silhouette -> closer / large) or
    / f (too close: larger -> farther / large), f ~ U(factor). One sample per object, the classes
    alternate; splits train / test. Writes root/crops, root/samples.parquet; returns the paths."""
    root = Path(root)
    crops = root / "crops"
    (crops / "00000").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rows = []
    for ann in range(n_train + n_test):
        category = list(CATEGORIES)[ann % len(CATEGORIES)]
        gt = fixture_object(rng, category)
        crop_rel = f"00000/{ann}.jpg"
        colour = list(COLOURS.values())[int(rng.integers(len(COLOURS)))]
        cv2.imwrite(str(crops / crop_rel), cv2.cvtColor(silhouette_crop(gt, colour, rng), cv2.COLOR_RGB2BGR))
        f = float(rng.uniform(*factor))
        too_far = ann % 2 == 0
        depth = gt.depth * (f if too_far else 1.0 / f)
        slot = SLOTS[2] if too_far else SLOTS[5]  # closer / large, farther / large
        split = "train" if ann < n_train else "test"
        rows.append(sample_row(ann, slot, (depth - gt.depth) / gt.s_obj, gt, crop_rel, category, split))
    path = root / "samples.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return {"samples": path, "crops": crops}


def sample_row(ann: int, slot, r: float, gt: Box3D, crop_rel: str, category: str, split: str) -> dict:
    """One samples.parquet row (the contract's columns that the VLM reads, plus a few more)."""
    moved = gt.shifted_depth(r * gt.s_obj)
    a = slot.action
    return {
        "sample_id": f"{ann}_{slot.index}",
        "ann_id": ann,
        "slot": slot.index,
        "r": r,
        "delta_z": r * gt.s_obj,
        "target_direction": int(a.direction),
        "target_magnitude": int(a.magnitude),
        "target_tokens": a.tokens,
        "depth": moved.depth,
        "gt_depth": gt.depth,
        "s_obj": gt.s_obj,
        "center_cam": moved.center.tolist(),
        "gt_center_cam": gt.center.tolist(),
        "dimensions": gt.dims.tolist(),
        "R_cam": gt.R.reshape(9).tolist(),
        "K": FIXTURE_K.reshape(9).tolist(),
        "crop_path": crop_rel,
        **CropTransform(0.0, 0.0, 1.0, 336).to_dict(),
        "category_name": category,
        "dataset": "vlm-fixture",
        "split": split,
    }

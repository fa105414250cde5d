"""A seeded, hand-built KITTI evaluation case large enough for meaningful R40 numbers.

`write_parity_case(root, seed)` writes root/label_2 and root/results (KITTI txt, %.2f fields,
scores with 2 decimals so that ties occur) for 80 frames with, per frame, about 6 Cars, 3 Vans,
5 Pedestrians, 1 Person_sitting, 6 Cyclists, 1 Truck, 1 Misc and 2 DontCare regions, over all
occlusion / truncation levels and 2D heights from ~15 to ~200 px, so that every class has more
than 41 valid GT at every difficulty. Detections: noisy copies of most objects (IoU spread
around the 0.5 / 0.7 thresholds), duplicates, Car detections on Vans, Trucks and Misc,
detections under 25 px, false positives inside DontCare regions and random false positives.

Reference values for this case (seed 0) were computed with the mmdetection3d 1.4.0 port of the
devkit (kitti_utils/eval.py, rotate IoU on numba's CUDA simulator); see tests/eval/test_kitti_eval.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
W, H = 1242.0, 375.0
# class -> (count per frame, mean h, w, l)
CLASSES = {
    "Car": (6, 1.5, 1.6, 3.9),
    "Van": (3, 2.2, 1.9, 5.0),
    "Pedestrian": (5, 1.75, 0.6, 0.8),
    "Person_sitting": (1, 1.2, 0.6, 0.9),
    "Cyclist": (6, 1.7, 0.6, 1.8),
    "Truck": (1, 3.2, 2.6, 10.0),
    "Misc": (1, 1.5, 1.2, 2.5),
}


def kitti_corners(x, y, z, h, w, l, ry) -> np.ndarray:
    """Corners (8, 3) of a KITTI box (bottom-centre location), devkit computeBox3D."""
    c, s = math.cos(ry), math.sin(ry)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    xs = np.array([l, l, -l, -l, l, l, -l, -l]) / 2
    ys = np.array([0, 0, 0, 0, -h, -h, -h, -h])
    zs = np.array([w, -w, -w, w, w, -w, -w, w]) / 2
    return (R @ np.stack([xs, ys, zs])).T + np.array([x, y, z])


def image_box(x, y, z, h, w, l, ry) -> tuple[float, float, float, float] | None:
    """Projected 3D box clipped to the image, or None when it is behind or outside."""
    pts = kitti_corners(x, y, z, h, w, l, ry)
    if np.any(pts[:, 2] <= 0.5):
        return None
    uv = (K @ pts.T).T
    uv = uv[:, :2] / uv[:, 2:]
    x1, y1 = max(uv[:, 0].min(), 0.0), max(uv[:, 1].min(), 0.0)
    x2, y2 = min(uv[:, 0].max(), W), min(uv[:, 1].max(), H)
    if x2 - x1 < 2 or y2 - y1 < 2:
        return None
    return x1, y1, x2, y2


def line(cls, trunc, occ, alpha, box, hwl, loc, ry, score=None) -> str:
    vals = [trunc, occ, alpha, *box, *hwl, *loc, ry]
    s = f"{cls} {vals[0]:.2f} {int(vals[1])} " + " ".join(f"{v:.2f}" for v in vals[2:])
    return s + (f" {score:.2f}" if score is not None else "")


def random_object(rng, cls):
    _, mh, mw, ml = CLASSES[cls]
    h, w, l = (m * rng.uniform(0.9, 1.1) for m in (mh, mw, ml))
    for _ in range(50):
        z = 4.0 + 66.0 * rng.uniform() ** 1.6  # more near objects: enough Easy ones
        x = rng.uniform(-0.45, 0.45) * z * W / K[0, 0]
        y = rng.uniform(1.4, 1.9)
        ry = rng.uniform(-math.pi, math.pi)
        box = image_box(x, y, z, h, w, l, ry)
        if box is not None:
            return (x, y, z), (h, w, l), ry, box
    return None


def noisy_detection(rng, loc, hwl, ry, box, sigma):
    """A detection near a GT: location noise sigma (m, 1.5 x along z), dims 3 %, yaw 0.05 rad, 2D box 3 px."""
    loc = tuple(np.asarray(loc) + rng.normal(0, sigma, 3) * np.array([1.0, 0.3, 1.5]))
    hwl = tuple(np.asarray(hwl) * rng.uniform(0.97, 1.03, 3))
    ry = ry + rng.normal(0, 0.05)
    box = tuple(np.asarray(box) + rng.normal(0, 3.0, 4))
    return loc, hwl, ry, box


def frame_lines(rng) -> tuple[list[str], list[str]]:
    gts, dts = [], []
    for cls, (count, *_) in CLASSES.items():
        for _ in range(count):
            obj = random_object(rng, cls)
            if obj is None:
                continue
            loc, hwl, ry, box = obj
            trunc = float(rng.choice([0.0, 0.0, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6]))
            occ = int(rng.choice([0, 0, 0, 0, 1, 1, 2, 3]))
            alpha = ry - math.atan2(loc[0], loc[2])
            gts.append(line(cls, trunc, occ, alpha, box, hwl, loc, ry))
            dts.extend(object_detections(rng, cls, loc, hwl, ry, box))
    for _ in range(2):
        x1, y1 = rng.uniform(0, W - 120), rng.uniform(100, H - 60)
        dc = (x1, y1, x1 + rng.uniform(30, 120), y1 + rng.uniform(25, 60))
        gts.append(line("DontCare", -1, -1, -10, dc, (-1, -1, -1), (-1000, -1000, -1000), -10))
        inner = (dc[0] + 2, dc[1] + 2, dc[2] - 2, dc[3] - 2)
        dts.append(line("Car", -1, -1, 0.0, inner, (1.5, 1.6, 3.9), (5.0, 1.6, 40.0), 0.3, rng.uniform(0, 1)))
    for _ in range(int(rng.integers(1, 4))):
        cls = str(rng.choice(["Car", "Pedestrian", "Cyclist"]))
        obj = random_object(rng, cls)
        if obj is not None:
            loc, hwl, ry, box = obj
            dts.append(line(cls, -1, -1, ry - math.atan2(loc[0], loc[2]), box, hwl, loc, ry, rng.uniform(0, 1)))
    return gts, dts


def object_detections(rng, cls, loc, hwl, ry, box) -> list[str]:
    """0-2 detections of one GT object (a Car detection for Van / Truck / Misc GT)."""
    det_cls = {"Van": "Car", "Truck": "Car", "Misc": "Car", "Person_sitting": "Pedestrian"}.get(cls, cls)
    if cls in ("Van", "Person_sitting") and rng.uniform() < 0.5:
        det_cls = cls
    out = []
    n = 0 if rng.uniform() < 0.15 else (2 if rng.uniform() < 0.12 else 1)
    for _ in range(n):
        sigma = float(rng.choice([0.02, 0.05, 0.1, 0.2, 0.4]))
        dloc, dhwl, dry, dbox = noisy_detection(rng, loc, hwl, ry, box, sigma)
        alpha = dry - math.atan2(dloc[0], dloc[2])
        out.append(line(det_cls, -1, -1, alpha, dbox, dhwl, dloc, dry, rng.uniform(0, 1)))
    return out


def write_parity_case(root: str | Path, seed: int = 0, n_frames: int = 80) -> list[str]:
    """Write root/label_2 and root/results; returns the frame ids (root/split.txt lists them)."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    (root / "label_2").mkdir(parents=True, exist_ok=True)
    (root / "results").mkdir(parents=True, exist_ok=True)
    ids = [f"{i:06d}" for i in range(n_frames)]
    for fid in ids:
        gts, dts = frame_lines(rng)
        (root / "label_2" / f"{fid}.txt").write_text("".join(g + "\n" for g in gts))
        (root / "results" / f"{fid}.txt").write_text("".join(d + "\n" for d in dts))
    (root / "split.txt").write_text("".join(i + "\n" for i in ids))
    return ids

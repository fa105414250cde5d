"""Lift a 2D box to a 3D box with a depth map (LabelAny3D / OVMono3D-GEO style; paper App.
"Oracle Study", foundation depth).

    surface depth z_s = a low percentile of the depth map over the box's central region
    centre depth  z_c = z_s + offset / |ray|,  offset = 1 / (2 sum_i |R_i . r| / d_i)

The offset is the mean distance, along the unit ray r through the box centre, from the box's
visible surface to its centre: a cuboid face with normal R_i (extent d_i along it) is seen with
projected area proportional to A_i |R_i . r| and its centre lies e_i |R_i . r| in front of the
box centre (e_i = d_i / 2); with A_i e_i = V / 2 for every face, the area-weighted mean is
V / (2 sum_i A_i |R_i . r|) = 1 / (2 sum_i |R_i . r| / d_i). Seen face-on it is d / 2.

Dimensions: the category prior, or (dims: fit) the prior scaled so the projected cuboid matches
the 2D box. Rotation: the support plane (floor / road / table) is fitted to the depth map's
lower part by RANSAC, its normal is the objects' down axis; the allocentric yaw about it is
the one whose projected envelope best matches the 2D box by IoU (yaw: fit; mod pi) or 0.
The centre is back-projected through the 2D box centre with the image's own K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..detector.encoding import ray_frame, rotation_from
from ..geometry.box import Box3D, cuboid_corners
from ..geometry.camera import Camera
from ..geometry.project import NEAR_PLANE

DEFAULT_DOWN = np.array([0.0, 1.0, 0.0])
DIMS_SCALES = np.geomspace(0.6, 1.6, 21)


@dataclass
class Lifted:
    """One lifted object: its box, the surface depth read, the offset added and a confidence."""

    box: Box3D
    surface_depth: float
    offset: float
    score: float
    n_pixels: int


def inner_region(box2d: np.ndarray, fraction: float, width: int, height: int) -> tuple[int, int, int, int]:
    """Integer pixel bounds (x1, y1, x2, y2), exclusive ends, of the box's central region."""
    x1, y1, x2, y2 = (float(v) for v in box2d)
    cx, cy, hw, hh = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) * fraction / 2, (y2 - y1) * fraction / 2
    a, b = int(np.floor(max(cx - hw, 0))), int(np.floor(max(cy - hh, 0)))
    c, d = int(np.ceil(min(cx + hw, width - 1))) + 1, int(np.ceil(min(cy + hh, height - 1))) + 1
    return a, b, max(c, a + 1), max(d, b + 1)


def surface_depth(depth: np.ndarray, box2d: np.ndarray, fraction: float, percentile: float) -> tuple[float, int, float]:
    """(surface depth, pixels used, relative spread) of the region; depth NaN when no pixel is valid."""
    x1, y1, x2, y2 = inner_region(box2d, fraction, depth.shape[1], depth.shape[0])
    vals = depth[y1:y2, x1:x2]
    vals = vals[vals > 0]
    if vals.size == 0:
        return float("nan"), 0, float("nan")
    q25, q75 = np.percentile(vals, [25, 75])
    med = float(np.median(vals))
    return float(np.percentile(vals, percentile)), int(vals.size), float((q75 - q25) / max(med, 1e-6))


def surface_offset(dims: np.ndarray, R: np.ndarray, ray: np.ndarray) -> float:
    """Mean visible-surface-to-centre distance along the unit ray (metres); dims [w, h, l]."""
    extent = np.array([dims[2], dims[1], dims[0]])  # along local x (l), y (h), z (w)
    c = np.abs(R.T @ (ray / np.linalg.norm(ray)))  # (3,) |R_i . r|
    return float(1.0 / (2.0 * np.sum(c / extent)))


def unit_ray(camera: Camera, uv: np.ndarray) -> np.ndarray:
    ray = camera.backproject(np.asarray(uv, dtype=np.float64), 1.0)  # (3,), z = 1
    return ray / np.linalg.norm(ray)


def lifted_box(
    camera: Camera, uv: np.ndarray, z_surface: float, dims: np.ndarray, down: np.ndarray, alpha: float
) -> tuple[Box3D, float]:
    """The box with its centre on the ray through uv behind the surface point, and the offset."""
    ray = unit_ray(camera, uv)
    probe = ray * z_surface / ray[2]
    R = rotation_from(down, alpha, probe)  # allocentric: the same R anywhere on this ray
    off = surface_offset(dims, R, ray)
    center = ray * (z_surface / ray[2] + off)  # distance along the ray: surface + offset
    return Box3D(center, dims, R), off


def box_iou_1(env: np.ndarray, box2d: np.ndarray) -> np.ndarray:
    """IoU (C,) of envelopes (C, 4) with one xyxy box (4,)."""
    iw = np.clip(np.minimum(env[:, 2], box2d[2]) - np.maximum(env[:, 0], box2d[0]), 0.0, None)
    ih = np.clip(np.minimum(env[:, 3], box2d[3]) - np.maximum(env[:, 1], box2d[1]), 0.0, None)
    inter = iw * ih
    union = (env[:, 2] - env[:, 0]) * (env[:, 3] - env[:, 1]) + (box2d[2] - box2d[0]) * (box2d[3] - box2d[1]) - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def candidate_envelopes(camera: Camera, centers: np.ndarray, dims: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Envelopes (C, 4) of candidate boxes clipped to the image; NaN rows when a corner is behind."""
    corners = cuboid_corners(centers, dims, R)  # (C, 8, 3)
    front = corners[..., 2].min(axis=1) > NEAR_PLANE  # (C,)
    uvw = corners @ camera.K.T  # (C, 8, 3)
    uv = uvw[..., :2] / np.where(front[:, None, None], uvw[..., 2:3], 1.0)
    env = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)  # (C, 4)
    env[:, [0, 2]] = np.clip(env[:, [0, 2]], 0.0, camera.width - 1.0)
    env[:, [1, 3]] = np.clip(env[:, [1, 3]], 0.0, camera.height - 1.0)
    env[~front] = np.nan
    return env


def rotations_about(down: np.ndarray, alphas: np.ndarray, center: np.ndarray) -> np.ndarray:
    """rotation_from(down, a, center) for every a (A,) at once: (A, 3, 3)."""
    g = down / np.linalg.norm(down)
    side, fwd = ray_frame(center, g)
    x = np.cos(alphas)[:, None] * side[None] + np.sin(alphas)[:, None] * fwd[None]  # (A, 3)
    return np.stack([x, np.broadcast_to(g, x.shape), np.cross(x, g)], axis=2)


def fit_shape(
    camera: Camera,
    box2d: np.ndarray,
    z_surface: float,
    prior: np.ndarray,
    down: np.ndarray,
    yaw_steps: int,
    fit_yaw: bool,
    fit_dims: bool,
) -> tuple[Box3D, float]:
    """The (yaw, dims scale) whose projected envelope (clipped to the image) best matches box2d,
    all candidates at once; returns the box and its surface offset."""
    box2d = np.asarray(box2d, dtype=np.float64)
    ray = unit_ray(camera, (box2d[:2] + box2d[2:]) / 2.0)
    probe = ray * z_surface / ray[2]
    alphas = np.arange(yaw_steps) * np.pi / yaw_steps if fit_yaw else np.zeros(1)
    scales = DIMS_SCALES if fit_dims else np.ones(1)
    Rs = rotations_about(down, alphas, probe)  # (A, 3, 3)
    R = np.repeat(Rs, len(scales), axis=0)  # (C, 3, 3)
    dims = np.tile(prior[None] * scales[:, None], (len(alphas), 1))  # (C, 3)
    extent = dims[:, [2, 1, 0]]  # along local x (l), y (h), z (w)
    c = np.abs(np.einsum("cji,j->ci", R, ray))  # (C, 3) |R_i . r|
    off = 1.0 / (2.0 * np.sum(c / extent, axis=1))  # (C,)
    centers = ray[None] * (z_surface / ray[2] + off)[:, None]  # (C, 3)
    env = candidate_envelopes(camera, centers, dims, R)
    iou = np.where(np.isnan(env[:, 0]), -1.0, box_iou_1(np.nan_to_num(env), box2d))
    k = int(np.argmax(iou))
    return Box3D(centers[k], dims[k], R[k]), float(off[k])


def fit_down(
    depth: np.ndarray,
    camera: Camera,
    rng: np.random.Generator,
    iters: int = 128,
    lower_fraction: float = 0.5,
    max_points: int = 2000,
) -> np.ndarray:
    """The support plane's downward normal (3,) from the lower part of the depth map (RANSAC,
    inlier band 2% of the depth); DEFAULT_DOWN when too few points or no near-horizontal plane."""
    h, w = depth.shape
    top = int(h * (1 - lower_fraction))
    vs, us = np.nonzero(depth[top:] > 0)
    if len(vs) < 50:
        return DEFAULT_DOWN.copy()
    pick = rng.choice(len(vs), min(max_points, len(vs)), replace=False)
    uv = np.stack([us[pick], vs[pick] + top], axis=1).astype(np.float64)
    pts = camera.backproject(uv, depth[uv[:, 1].astype(int), uv[:, 0].astype(int)])  # (P, 3)
    tri = pts[rng.integers(0, len(pts), size=(iters, 3))]  # (I, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (I, 3)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n[ok] / norm[ok, None]
    n = n * np.sign(n[:, 1:2] + 1e-12)  # orient downwards (+y)
    keep = n[:, 1] >= 0.5  # within 60 degrees of the camera's down axis: a support, not a wall
    n, a = n[keep], tri[ok][keep, 0]
    if not len(n):
        return DEFAULT_DOWN.copy()
    dist = np.abs(np.einsum("pk,ik->ip", pts, n) - np.sum(a * n, axis=1)[:, None])  # (I, P)
    count = np.sum(dist < 0.02 * pts[None, :, 2], axis=1)
    best = int(np.argmax(count))
    return DEFAULT_DOWN.copy() if count[best] < 0.2 * len(pts) else n[best]


def lift_box(
    depth: np.ndarray,
    camera: Camera,
    box2d: np.ndarray,
    prior: np.ndarray,
    down: np.ndarray,
    fraction: float,
    percentile: float,
    yaw_steps: int,
    fit_yaw: bool,
    fit_dims: bool,
) -> Lifted | None:
    """The lifted 3D box of one 2D box, or None when the region has no valid depth."""
    z_s, n, spread = surface_depth(depth, box2d, fraction, percentile)
    if not np.isfinite(z_s) or z_s <= 0:
        return None
    box, off = fit_shape(camera, box2d, z_s, np.asarray(prior, dtype=np.float64), down, yaw_steps, fit_yaw, fit_dims)
    return Lifted(box, z_s, off, float(1.0 / (1.0 + spread)), n)


__all__ = [
    "Lifted",
    "fit_down",
    "fit_shape",
    "inner_region",
    "lift_box",
    "lifted_box",
    "surface_depth",
    "surface_offset",
]

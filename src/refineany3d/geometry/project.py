"""Projection of boxes into an image: near-plane-clipped wireframes and 2D envelopes.

A box partly behind the camera cannot be projected corner by corner (points with z <= 0 flip
through the image). Each of the 12 edges is clipped at the plane z = near first, so what is
drawn and what the envelope spans is exactly the visible part of the cuboid in front of near.
"""

from __future__ import annotations

import numpy as np

from .box import EDGES, Box3D
from .camera import Camera

NEAR_PLANE = 0.1  # metres


def clip_segments_near(p: np.ndarray, q: np.ndarray, near: float = NEAR_PLANE) -> tuple[np.ndarray, np.ndarray]:
    """Clip 3D segments p -> q (K, 3) at z = near; returns the kept parts (J, 2, 3) and their ids (J,)."""
    zp, zq = p[:, 2], q[:, 2]
    keep = (zp > near) | (zq > near)
    denom = np.where(zq - zp == 0, 1.0, zq - zp)
    t = np.clip((near - zp) / denom, 0.0, 1.0)  # (K,) where the segment crosses z = near
    cut = p + t[:, None] * (q - p)
    p = np.where((zp > near)[:, None], p, cut)
    q = np.where((zq > near)[:, None], q, cut)
    return np.stack([p, q], axis=1)[keep], np.nonzero(keep)[0]


def clip_edges_near(corners: np.ndarray, near: float = NEAR_PLANE) -> tuple[np.ndarray, np.ndarray]:
    """Clip the 12 edges of a box (corners (8, 3)) at z = near: segments (K, 2, 3), edge ids (K,)."""
    return clip_segments_near(corners[EDGES[:, 0]], corners[EDGES[:, 1]], near)


def wireframe_segments(box: Box3D, camera: Camera, near: float = NEAR_PLANE) -> tuple[np.ndarray, np.ndarray]:
    """Pixel segments (K, 2, 2) of the visible edges and which of the 12 edges each is (K,)."""
    seg3d, ids = clip_edges_near(box.corners(), near)
    if len(seg3d) == 0:
        return np.zeros((0, 2, 2)), ids
    return camera.project(seg3d), ids  # (K, 2, 2)


def projected_envelope(box: Box3D, camera: Camera, near: float = NEAR_PLANE) -> np.ndarray | None:
    """bbox2D_proj: [x1, y1, x2, y2] around the projected cuboid (clipped at near), not clipped to
    the image. None when the whole box is behind the near plane."""
    seg, _ = wireframe_segments(box, camera, near)
    if len(seg) == 0:
        return None
    pts = seg.reshape(-1, 2)
    return np.concatenate([pts.min(0), pts.max(0)])


def truncated_envelope(box: Box3D, camera: Camera, near: float = NEAR_PLANE) -> np.ndarray | None:
    """bbox2D_trunc: the projected envelope clipped to the image; None if nothing is in view."""
    env = projected_envelope(box, camera, near)
    if env is None:
        return None
    clipped = camera.clip_box(env)
    if clipped[2] <= clipped[0] or clipped[3] <= clipped[1]:
        return None
    return clipped


def geometric_truncation(box: Box3D, camera: Camera) -> float:
    """1 - area(trunc) / area(proj): how much of the projected cuboid envelope leaves the image."""
    proj = projected_envelope(box, camera)
    trunc = truncated_envelope(box, camera)
    if proj is None or trunc is None:
        return 1.0
    return float(1.0 - box_area(trunc) / max(box_area(proj), 1e-12))


def box_area(b: np.ndarray) -> float:
    return float(max(b[2] - b[0], 0.0) * max(b[3] - b[1], 0.0))


def corners_batch_project(corners: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (N, 8, 2) of corner arrays (N, 8, 3) under K (3, 3); all corners must be in front."""
    uvw = corners @ np.asarray(K, dtype=np.float64).T  # (N, 8, 3)
    return uvw[..., :2] / uvw[..., 2:3]

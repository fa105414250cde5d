"""Scene geometry as a second opinion on depth: the ground plane of one image (issue 12).

Every object of a street, room or tabletop image stands on one plane (road, floor, table top).
The depth that plane gives an object does not depend on the object's size, the one thing a
wireframe crop cannot see (a 7 % larger car looks exactly like a 7 % closer one;
docs/refinement.md). Per image, from the DETECTOR's boxes only (never GT):

1. the plane n . X = h (n: unit normal pointing down, camera frame; h: camera height) is fitted
   by robust Gauss-Newton over (pitch, roll, h): each box's lowest bottom corner B at the
   detector's depth should satisfy n . B = h (sd: h x the detector's relative depth error), each
   box's up axis (its R[:, 1], the detector's tilt) votes for n, and Gaussian priors on h,
   pitch and roll (params `scene.priors`, per sub-dataset; KITTI: 1.65 m) close the system;
2. leave-one-out: the plane used for object i is fitted WITHOUT object i, so its ground depth
   holds none of its own depth error (the errors are then nearly independent and can be fused);
3. two ground depths of object i: `row`: the ray through its 2D box's bottom row (at the column
   of its lowest projected corner) meets the plane at G; the box moves along its own ray until
   that corner has G's depth (no size in it; a 2D box cut by the image's bottom edge, or a row at
   or above the horizon, gives none). `center`: the box moves along its own ray until its bottom
   face lies on the plane (uses the detector's height, not the 2D box);
4. their log-depth sds (`center` also carries the box's own size error, which explodes for an
   object about as tall as the camera height): the fit's covariance (inflated by chi2 / dof when the boxes disagree, so an
   inconsistent frame gets no weight) propagated through a numerical Jacobian, plus 1 px of
   bottom-row noise.

    fit = fit_ground(boxes, prior, rel_sd=0.07)               # GroundFit (pitch, roll, h, cov)
    hints = ground_hints(boxes, boxes2d, K, (W, H), prior)    # one GroundHint (or None) per box

Angles are radians; pitch > 0 looks down. n(pitch, roll) = (-sin roll, cos roll cos pitch,
cos roll sin pitch).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..geometry.box import Box3D

GN_ITERS = 6  # Gauss-Newton / IRLS iterations
ROBUST_C = 2.5  # Cauchy scale of the bottom residuals, in sds
MIN_RAY_DOWN = 1e-3  # n . ray below this: the bottom row is at or above the horizon
ROW_NOISE_PX = 1.0
DIMS_SD = 0.07  # relative sd of a detector's object size: the `center` depth's own error term


@dataclass(frozen=True)
class GroundPrior:
    """Gaussian prior of one sub-dataset's camera: height (m) and pitch / roll (radians)."""

    height: float
    height_sd: float
    pitch: float = 0.0
    pitch_sd: float = 0.05
    roll_sd: float = 0.02
    tilt_sd: float = 0.05  # sd of one detector box's up axis around the true normal

    def __post_init__(self) -> None:
        if self.height <= 0 or min(self.height_sd, self.pitch_sd, self.roll_sd, self.tilt_sd) <= 0:
            raise ValueError(f"ground prior needs height > 0 and positive sds, got {self}")


@dataclass(frozen=True)
class GroundFit:
    """A fitted plane and its covariance over (pitch, roll, h)."""

    pitch: float
    roll: float
    height: float
    cov: np.ndarray  # (3, 3)
    n_boxes: int
    chi2_dof: float  # bottom residuals' chi2 / count (1 = as consistent as expected)

    @property
    def normal(self) -> np.ndarray:
        return normal_of(self.pitch, self.roll)


@dataclass(frozen=True)
class GroundHint:
    """The ground's two opinions on one object's depth (m) and the sds of their logs (None = none):
    `row` from the 2D box's bottom row (independent of the object's size) and `center` from the
    box's own ray and height (independent of the 2D box)."""

    row: float | None
    row_sd: float | None
    center: float | None
    center_sd: float | None
    n_boxes: int  # boxes of the image the plane was fitted on (the object itself excluded)
    chi2_dof: float


def normal_of(pitch: float, roll: float) -> np.ndarray:
    """The ground's down normal in the camera frame of a camera pitched down by `pitch`."""
    return np.array([-np.sin(roll), np.cos(roll) * np.cos(pitch), np.cos(roll) * np.sin(pitch)])


def angles_of(n: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) of a down normal (inverse of normal_of)."""
    n = np.asarray(n, dtype=np.float64) / np.linalg.norm(n)
    return float(np.arctan2(n[2], n[1])), float(-np.arcsin(np.clip(n[0], -1.0, 1.0)))


def down_axis(box: Box3D) -> np.ndarray:
    """The box's local y axis in the camera frame, signed to point down (+y of the image)."""
    u = box.R[:, 1]
    return u if u[1] >= 0 else -u


def lowest_corner(box: Box3D, n: np.ndarray) -> np.ndarray:
    """Offsets (4, 3) from the centre of the box's bottom face corners (farthest along n)."""
    off = box.corners() - box.center  # (8, 3)
    return off[np.argsort(off @ n)[-4:]]


def bottom_points(boxes: Sequence[Box3D], n: np.ndarray) -> np.ndarray:
    """(N, 3) the centre of each box's bottom face at the box's own depth."""
    return np.array([b.center + lowest_corner(b, n).mean(axis=0) for b in boxes]).reshape(-1, 3)


def fit_ground(boxes: Sequence[Box3D], prior: GroundPrior, rel_sd: float | Sequence[float] = 0.07) -> GroundFit:
    """Robust MAP plane from the boxes (may be empty: the prior alone)."""
    rel = np.broadcast_to(np.asarray(rel_sd, dtype=np.float64), (len(boxes),))
    ups = np.array([down_axis(b) for b in boxes]).reshape(-1, 3)  # (N, 3)
    x = np.array([prior.pitch, 0.0, prior.height])
    if len(boxes):
        p0, r0 = angles_of(np.median(ups, axis=0))
        x[:2] = [p0, r0]
        x[2] = float(np.median(bottom_points(boxes, normal_of(p0, r0)) @ normal_of(p0, r0)))
    w_rob = np.ones(len(boxes))
    for _ in range(GN_ITERS):
        B = bottom_points(boxes, normal_of(x[0], x[1]))  # (N, 3)
        r, J, sd = residuals(x, B, ups, rel, prior)
        sd = sd.copy()
        nb = len(boxes)
        if nb:
            z = r[:nb] / sd[:nb]
            w_rob = 1.0 / (1.0 + (z / ROBUST_C) ** 2)  # Cauchy IRLS weights
            sd[:nb] /= np.sqrt(w_rob)
        Jw, rw = J / sd[:, None], r / sd
        H = Jw.T @ Jw
        step = np.linalg.solve(H, -Jw.T @ rw)
        x = x + step
        if np.max(np.abs(step)) < 1e-7:
            break
    B = bottom_points(boxes, normal_of(x[0], x[1]))
    r, J, sd = residuals(x, B, ups, rel, prior)
    nb = len(boxes)
    chi2 = float(np.sum(w_rob * (r[:nb] / sd[:nb]) ** 2) / nb) if nb else 1.0
    Jw = J / sd[:, None]
    cov = np.linalg.inv(Jw.T @ Jw) * max(chi2, 1.0)
    return GroundFit(float(x[0]), float(x[1]), float(x[2]), cov, nb, chi2)


def residuals(x: np.ndarray, B: np.ndarray, ups: np.ndarray, rel: np.ndarray, prior: GroundPrior):
    """Residuals (M,), Jacobian (M, 3) and sds (M,) of: bottoms n.B - h, tilt votes (pitch_i -
    pitch, roll_i - roll), and the three priors."""
    p, r, h = x
    n = normal_of(p, r)
    dn_dp = np.array([0.0, -np.cos(r) * np.sin(p), np.cos(r) * np.cos(p)])
    dn_dr = np.array([-np.cos(r), -np.sin(r) * np.cos(p), -np.sin(r) * np.sin(p)])
    res = [B @ n - h]
    jac = [np.stack([B @ dn_dp, B @ dn_dr, -np.ones(len(B))], axis=1)]
    sds = [np.maximum(abs(h) * rel, 1e-3)]
    if len(ups):
        ang = np.array([angles_of(u) for u in ups])  # (N, 2)
        res += [p - ang[:, 0], r - ang[:, 1]]
        jac += [np.tile([1.0, 0.0, 0.0], (len(ups), 1)), np.tile([0.0, 1.0, 0.0], (len(ups), 1))]
        sds += [np.full(len(ups), prior.tilt_sd)] * 2
    res.append(np.array([p - prior.pitch, r, h - prior.height]))
    jac.append(np.eye(3))
    sds.append(np.array([prior.pitch_sd, prior.roll_sd, prior.height_sd]))
    return np.concatenate(res), np.concatenate(jac), np.concatenate(sds)


def ground_depth(box: Box3D, box2d: np.ndarray, K: np.ndarray, pitch: float, roll: float, h: float,
                 row: float | None = None) -> float | None:
    """Depth at which the box's lowest projected corner sits where the 2D box's bottom row meets the
    plane (None: at / above the horizon, or behind the camera)."""
    n = normal_of(pitch, roll)
    offs = lowest_corner(box, n)  # (4, 3)
    pts = box.center + offs  # (4, 3)
    uvw = pts @ np.asarray(K).T  # (4, 3)
    if np.any(uvw[:, 2] <= 0):
        return None
    k = int(np.argmax(uvw[:, 1] / uvw[:, 2]))
    u = uvw[k, 0] / uvw[k, 2]
    v = float(box2d[3]) if row is None else row
    ray = np.linalg.solve(np.asarray(K, dtype=np.float64), np.array([u, v, 1.0]))
    down = float(n @ ray)
    if down <= MIN_RAY_DOWN:
        return None
    G = ray * (h / down)
    d = float(G[2] - offs[k, 2])
    return d if d > 0 else None


def center_ground_depth(box: Box3D, pitch: float, roll: float, h: float) -> float | None:
    """Depth at which the box's bottom face lies on the plane, moving along its own ray (uses the
    box's height, not its 2D box; None when the ray does not descend to the raised plane)."""
    n = normal_of(pitch, roll)
    down = float(n @ box.center)  # along the ray: n . (s c) = s n . c
    if down <= MIN_RAY_DOWN * box.depth:
        return None
    s = (h - float(n @ lowest_corner(box, n).mean(axis=0))) / down
    return float(s * box.depth) if s > 0 else None


def propagated_log_sd(fn, x: np.ndarray, cov: np.ndarray, d0: float) -> float | None:
    """sd of log fn(x) under cov(x), by a numerical Jacobian (None where fn is undefined nearby)."""
    grad = np.zeros(3)
    for j, eps in enumerate((1e-4, 1e-4, 1e-4 * max(abs(x[2]), 1e-3))):
        x1 = x.copy()
        x1[j] += eps
        d1 = fn(*x1)
        if d1 is None:
            return None
        grad[j] = (np.log(d1) - np.log(d0)) / eps
    return float(np.sqrt(max(grad @ cov @ grad, 0.0)))


def hint_from_fit(box: Box3D, box2d: np.ndarray | None, K: np.ndarray, fit: GroundFit) -> GroundHint | None:
    """The two ground depths and their log-sds (the fit's covariance, plus 1 px of row noise for
    the contact-row one, propagated); None when neither exists."""
    x = np.array([fit.pitch, fit.roll, fit.height])
    row = ground_depth(box, box2d, K, *x) if box2d is not None else None
    row_sd = None
    if row is not None:
        row_sd = propagated_log_sd(lambda p, r, h: ground_depth(box, box2d, K, p, r, h), x, fit.cov, row)
        d_row = ground_depth(box, box2d, K, *x, row=float(box2d[3]) + ROW_NOISE_PX)
        row_sd = None if row_sd is None or d_row is None else float(np.hypot(row_sd, np.log(d_row / row)))
    ctr = center_ground_depth(box, *x)
    ctr_sd = propagated_log_sd(lambda p, r, h: center_ground_depth(box, p, r, h), x, fit.cov, ctr) if ctr else None
    if ctr_sd is not None:  # the box's own size error: z ~ (h - n.o) / n.c, o the bottom face's offset
        n = fit.normal
        below = float(n @ lowest_corner(box, n).mean(axis=0))
        ctr_sd = float(np.hypot(ctr_sd, DIMS_SD * abs(below) / max(fit.height - below, 1e-6)))
    row, ctr = (row if row_sd is not None else None), (ctr if ctr_sd is not None else None)
    if row is None and ctr is None:
        return None
    return GroundHint(row, row_sd, ctr, ctr_sd, fit.n_boxes, fit.chi2_dof)


def ground_hints(boxes: Sequence[Box3D], boxes2d: Sequence[np.ndarray], K: np.ndarray,
                 image_size: tuple[int, int], prior: GroundPrior,
                 rel_sd: float | Sequence[float] = 0.07) -> list[GroundHint | None]:
    """One leave-one-out ground hint per box of ONE image (None where the plane gives none)."""
    rel = np.broadcast_to(np.asarray(rel_sd, dtype=np.float64), (len(boxes),))
    out: list[GroundHint | None] = []
    for i, (box, b2) in enumerate(zip(boxes, boxes2d)):
        cut = b2 is None or float(b2[3]) >= image_size[1] - 1.5  # cut by the bottom edge: no contact row
        others = [b for j, b in enumerate(boxes) if j != i]
        fit = fit_ground(others, prior, [rel[j] for j in range(len(boxes)) if j != i])
        out.append(hint_from_fit(box, None if cut else np.asarray(b2, dtype=np.float64), K, fit))
    return out


__all__ = ["GroundFit", "GroundHint", "GroundPrior", "angles_of", "bottom_points", "fit_ground", "ground_depth",
           "ground_hints", "hint_from_fit", "normal_of", "center_ground_depth"]

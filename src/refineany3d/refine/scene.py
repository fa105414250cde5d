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
   object about as tall as the camera height): the fit's covariance (inflated by chi2 / dof when the boxes
   disagree, so an
   inconsistent frame gets no weight) propagated through a numerical Jacobian, plus 1 px of
   bottom-row noise.

    fit = fit_ground(boxes, prior, rel_sd=0.07)               # GroundFit (pitch, roll, h, cov)
    hints = ground_hints(boxes, boxes2d, K, (W, H), prior)    # one GroundHint (or None) per box

Angles are radians; pitch > 0 looks down. n(pitch, roll) = (-sin roll, cos roll cos pitch,
cos roll sin pitch).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry.box import Box3D

GN_ITERS = 6  # Gauss-Newton / IRLS iterations
ROBUST_C = 2.5  # Cauchy scale of the bottom residuals, in sds
MIN_RAY_DOWN = 1e-3  # n . ray below this: the bottom row is at or above the horizon
ROW_NOISE_PX = 1.0
DIMS_SD = 0.07  # relative sd of a detector's object size: the `center` depth's own error term
LOO_CELLS = 65536  # (fits x boxes) of one vectorised leave-one-out call: ~50 MB of temporaries at most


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


@dataclass(frozen=True)
class BoxArrays:
    """The boxes of one image as arrays, built once: every fit and hint below is vectorised over
    boxes, leave-one-out fits and Jacobian steps (no per-box Python in the hot path)."""

    offs: np.ndarray  # (N, 8, 3) corners minus centre
    centers: np.ndarray  # (N, 3)
    ups: np.ndarray  # (N, 3) down axes
    ang: np.ndarray  # (N, 2) (pitch, roll) each up axis votes for

    @classmethod
    def of(cls, boxes: Sequence[Box3D]) -> BoxArrays:
        centers = np.array([b.center for b in boxes], dtype=np.float64).reshape(-1, 3)
        offs = np.array([b.corners() for b in boxes], dtype=np.float64).reshape(-1, 8, 3) - centers[:, None]
        ups = np.array([down_axis(b) for b in boxes], dtype=np.float64).reshape(-1, 3)
        ang = np.array([angles_of(u) for u in ups], dtype=np.float64).reshape(-1, 2)
        return cls(offs, centers, ups, ang)

    def __len__(self) -> int:
        return len(self.centers)


def normals_of(x: np.ndarray) -> np.ndarray:
    """(M, 3) down normals of parameter rows x (M, >= 2) = (pitch, roll, ...)."""
    p, r = x[:, 0], x[:, 1]
    return np.stack([-np.sin(r), np.cos(r) * np.cos(p), np.cos(r) * np.sin(p)], axis=1)


def bottom_offsets(offs: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(M, N, 4, 3) the 4 corner offsets of each box farthest along each normal n (M, 3): the
    normals shared by all boxes (one per fit)."""
    shared = np.broadcast_to(n[None], (offs.shape[0],) + n.shape)  # (N, M, 3)
    return own_bottom_offsets(offs, shared).swapaxes(0, 1)


def lowest_corner(box: Box3D, n: np.ndarray) -> np.ndarray:
    """Offsets (4, 3) from the centre of the box's bottom face corners (farthest along n)."""
    a = BoxArrays.of([box])
    return bottom_offsets(a.offs, np.asarray(n, dtype=np.float64)[None])[0, 0]


def bottom_points(boxes: Sequence[Box3D], n: np.ndarray) -> np.ndarray:
    """(N, 3) the centre of each box's bottom face at the box's own depth."""
    a = BoxArrays.of(boxes)
    return a.centers + bottom_offsets(a.offs, np.asarray(n, dtype=np.float64)[None])[0].mean(axis=1)


def fit_ground(boxes: Sequence[Box3D], prior: GroundPrior, rel_sd: float | Sequence[float] = 0.07) -> GroundFit:
    """Robust MAP plane from the boxes (may be empty: the prior alone)."""
    a = BoxArrays.of(boxes)
    rel = np.broadcast_to(np.asarray(rel_sd, dtype=np.float64), (len(a),))
    return fit_ground_many(a, prior, rel, np.ones((1, len(a)), dtype=bool))[0]


def initial_params(a: BoxArrays, prior: GroundPrior, use: np.ndarray) -> np.ndarray:
    """(F, 3) starting (pitch, roll, h) per fit: the median up axis and bottom of its boxes."""
    x = np.tile([prior.pitch, 0.0, prior.height], (len(use), 1))
    some = use.any(axis=1)
    if not some.any():
        return x
    ups = np.where(use[:, :, None], a.ups[None], np.nan)  # (F, N, 3)
    med = np.nanmedian(ups[some], axis=1)  # (F', 3)
    med /= np.linalg.norm(med, axis=1, keepdims=True)
    x[some, 0] = np.arctan2(med[:, 2], med[:, 1])
    x[some, 1] = -np.arcsin(np.clip(med[:, 0], -1.0, 1.0))
    n = normals_of(x[some])  # (F', 3)
    B = a.centers[None] + bottom_offsets(a.offs, n).mean(axis=2)  # (F', N, 3)
    x[some, 2] = np.nanmedian(np.where(use[some], np.einsum("fnc,fc->fn", B, n), np.nan), axis=1)
    return x


def bottom_terms(a: BoxArrays, x: np.ndarray, rel: np.ndarray):
    """Bottom residuals n.B - h (F, N), their Jacobian (F, N, 3) and sds (F, N)."""
    p, r = x[:, 0], x[:, 1]
    n = normals_of(x)  # (F, 3)
    dn_dp = np.stack([np.zeros_like(p), -np.cos(r) * np.sin(p), np.cos(r) * np.cos(p)], axis=1)
    dn_dr = np.stack([-np.cos(r), -np.sin(r) * np.cos(p), -np.sin(r) * np.sin(p)], axis=1)
    B = a.centers[None] + bottom_offsets(a.offs, n).mean(axis=2)  # (F, N, 3)
    res = np.einsum("fnc,fc->fn", B, n) - x[:, 2:3]
    J = np.stack([np.einsum("fnc,fc->fn", B, dn_dp), np.einsum("fnc,fc->fn", B, dn_dr), -np.ones_like(res)], axis=2)
    sd = np.maximum(np.abs(x[:, 2:3]) * rel[None], 1e-3)
    return res, J, sd


def normal_equations(a: BoxArrays, x: np.ndarray, prior: GroundPrior, terms, wb: np.ndarray):
    """H (F, 3, 3) and gradient g (F, 3) of the weighted least squares: the bottom `terms` with
    weights wb / sd^2 (wb: 0 for a box left out, the IRLS weight otherwise), tilt votes, priors."""
    res, J, sd = terms
    w = wb / sd**2  # (F, N)
    Jt = J.transpose(0, 2, 1) * w[:, None, :]  # (F, 3, N)
    H = Jt @ J  # (F, 3, 3)
    g = (Jt @ res[:, :, None])[:, :, 0]  # (F, 3)
    inc = (wb > 0).astype(np.float64)  # tilt votes of the boxes in the fit
    t2 = prior.tilt_sd**2
    cnt = inc.sum(1)
    H[:, 0, 0] += cnt / t2
    H[:, 1, 1] += cnt / t2
    g[:, :2] += (cnt[:, None] * x[:, :2] - inc @ a.ang) / t2
    psd = np.array([prior.pitch_sd, prior.roll_sd, prior.height_sd])
    H += np.diag(1.0 / psd**2)[None]
    g += (x - np.array([prior.pitch, 0.0, prior.height])[None]) / psd**2
    return H, g


def fit_ground_many(a: BoxArrays, prior: GroundPrior, rel: np.ndarray, use: np.ndarray) -> list[GroundFit]:
    """F robust MAP planes at once, fit f from the boxes use[f] (F, N) bool: the leave-one-out
    fits of one image are use = ~eye(N). Each fit stops on its own when its step is < 1e-7."""
    F = len(use)
    useF = use.astype(np.float64)
    x = initial_params(a, prior, use)
    w_rob = useF.copy()
    active = np.ones(F, dtype=bool)
    for _ in range(GN_ITERS):
        terms = bottom_terms(a, x, rel)
        w_new = useF / (1.0 + (terms[0] / terms[2] / ROBUST_C) ** 2)  # Cauchy IRLS weights
        w_rob[active] = w_new[active]
        H, g = normal_equations(a, x, prior, terms, w_rob)
        step = np.linalg.solve(H, -g[:, :, None])[:, :, 0]  # (F, 3)
        x[active] += step[active]
        active &= np.max(np.abs(step), axis=1) >= 1e-7
        if not active.any():
            break
    terms = bottom_terms(a, x, rel)
    H, _ = normal_equations(a, x, prior, terms, useF)
    res, _, sd = terms
    nb = use.sum(axis=1)
    chi2 = np.where(nb > 0, np.sum(w_rob * (res / sd) ** 2, axis=1) / np.maximum(nb, 1), 1.0)
    cov = np.linalg.inv(H) * np.maximum(chi2, 1.0)[:, None, None]
    return [
        GroundFit(float(x[f, 0]), float(x[f, 1]), float(x[f, 2]), cov[f], int(nb[f]), float(chi2[f])) for f in range(F)
    ]


def own_bottom_offsets(offs: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(N, M, 4, 3) the 4 corner offsets of box i farthest along each of ITS normals n (N, M, 3)."""
    proj = np.einsum("nkc,nmc->nmk", offs, n)  # (N, M, 8)
    idx = np.argsort(proj, axis=-1)[..., -4:]  # (N, M, 4)
    return offs[np.arange(offs.shape[0])[:, None, None], idx]


def ground_depths(centers: np.ndarray, offs: np.ndarray, K: np.ndarray, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Contact-row depths (N, M) of N boxes (centres (N, 3), offsets (N, 8, 3)), box i under its M
    planes X[i] (N, M, 3) with bottom rows rows[i] (N, M); NaN where undefined (at / above the
    horizon, behind the camera, or a NaN row)."""
    K = np.asarray(K, dtype=np.float64)
    n = normals_of(X.reshape(-1, 3)).reshape(X.shape)  # (N, M, 3)
    offs4 = own_bottom_offsets(offs, n)  # (N, M, 4, 3)
    uvw = (centers[:, None, None] + offs4) @ K.T  # (N, M, 4, 3)
    z = uvw[..., 2]
    ok = np.all(z > 0, axis=2)
    k = np.argmax(uvw[..., 1] / np.where(z > 0, z, 1.0), axis=2)[..., None]  # (N, M, 1)
    sel_z = np.take_along_axis(z, k, 2)[..., 0]
    u = np.take_along_axis(uvw[..., 0], k, 2)[..., 0] / np.where(sel_z != 0, sel_z, 1.0)
    rays = np.stack([u, rows, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T  # (N, M, 3)
    down = np.sum(n * rays, axis=-1)
    ok &= down > MIN_RAY_DOWN
    d = rays[..., 2] * (X[..., 2] / np.where(ok, down, 1.0)) - np.take_along_axis(offs4[..., 2], k, 2)[..., 0]
    ok &= d > 0
    return np.where(ok, d, np.nan)


def center_ground_depths(centers: np.ndarray, offs: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Bottom-face-on-plane depths (N, M) of N boxes, box i under its M planes X[i] (N, M, 3);
    NaN where undefined."""
    n = normals_of(X.reshape(-1, 3)).reshape(X.shape)  # (N, M, 3)
    down = np.einsum("nmc,nc->nm", n, centers)
    below = np.sum(own_bottom_offsets(offs, n).mean(axis=2) * n, axis=-1)  # (N, M)
    ok = down > MIN_RAY_DOWN * centers[:, 2:3]
    s = (X[..., 2] - below) / np.where(ok, down, 1.0)
    ok &= s > 0
    return np.where(ok, s * centers[:, 2:3], np.nan)


def ground_depth(
    box: Box3D, box2d: np.ndarray, K: np.ndarray, pitch: float, roll: float, h: float, row: float | None = None
) -> float | None:
    """Depth at which the box's lowest projected corner sits where the 2D box's bottom row meets the
    plane (None: at / above the horizon, or behind the camera)."""
    a = BoxArrays.of([box])
    v = float(box2d[3]) if row is None else row
    d = ground_depths(a.centers, a.offs, K, np.array([[[pitch, roll, h]]]), np.array([[v]]))[0, 0]
    return None if np.isnan(d) else float(d)


def center_ground_depth(box: Box3D, pitch: float, roll: float, h: float) -> float | None:
    """Depth at which the box's bottom face lies on the plane, moving along its own ray (uses the
    box's height, not its 2D box; None when the ray does not descend to the raised plane)."""
    a = BoxArrays.of([box])
    d = center_ground_depths(a.centers, a.offs, np.array([[[pitch, roll, h]]]))[0, 0]
    return None if np.isnan(d) else float(d)


JAC_EPS = np.array([1e-4, 1e-4, 1e-4])  # numerical-Jacobian steps of (pitch, roll, h / max(|h|, 1e-3))


def hints_of(a: BoxArrays, rows: np.ndarray, K: np.ndarray, fits: Sequence[GroundFit]) -> list[GroundHint | None]:
    """Box i's two ground depths under fits[i] and their log-sds (the fit's covariance through a
    numerical Jacobian, plus ROW_NOISE_PX of bottom-row noise for the contact-row one); rows (N,)
    is each 2D box's bottom row (NaN: no contact row). One vectorised call for all boxes."""
    x = np.array([[f.pitch, f.roll, f.height] for f in fits])  # (N, 3)
    eps = JAC_EPS[None] * np.stack([np.ones(len(x)), np.ones(len(x)), np.maximum(np.abs(x[:, 2]), 1e-3)], 1)
    X = np.concatenate([x[:, None], x[:, None] + eps[:, :, None] * np.eye(3)[None], x[:, None]], axis=1)  # (N, 5, 3)
    d_row = ground_depths(
        a.centers, a.offs, K, X, np.concatenate([np.repeat(rows[:, None], 4, 1), rows[:, None] + ROW_NOISE_PX], 1)
    )  # (N, 5)
    d_ctr = center_ground_depths(a.centers, a.offs, X[:, :4])  # (N, 4)
    n = normals_of(x)  # (N, 3)
    below = np.sum(own_bottom_offsets(a.offs, n[:, None])[:, 0].mean(axis=1) * n, axis=1)  # (N,)
    out: list[GroundHint | None] = []
    for i, fit in enumerate(fits):
        row = row_sd = ctr = ctr_sd = None
        sd = propagated_sd(d_row[i, :4], eps[i], fit.cov)
        if sd is not None and not np.isnan(d_row[i, 4]):
            row, row_sd = float(d_row[i, 0]), float(np.hypot(sd, np.log(d_row[i, 4] / d_row[i, 0])))
        sd = propagated_sd(d_ctr[i], eps[i], fit.cov)
        if sd is not None:  # the box's own size error: z ~ (h - n.o) / n.c, o the bottom face's offset
            ctr = float(d_ctr[i, 0])
            ctr_sd = float(np.hypot(sd, DIMS_SD * abs(below[i]) / max(fit.height - below[i], 1e-6)))
        out.append(
            None if row is None and ctr is None else GroundHint(row, row_sd, ctr, ctr_sd, fit.n_boxes, fit.chi2_dof)
        )
    return out


def propagated_sd(d: np.ndarray, eps: np.ndarray, cov: np.ndarray) -> float | None:
    """sd of log d under cov from d (4,) = the depth at x and at its three steps (None: undefined)."""
    if np.any(np.isnan(d)):
        return None
    grad = (np.log(d[1:]) - np.log(d[0])) / eps
    return float(np.sqrt(max(grad @ cov @ grad, 0.0)))


def hint_from_fit(box: Box3D, box2d: np.ndarray | None, K: np.ndarray, fit: GroundFit) -> GroundHint | None:
    """The two ground depths and their log-sds under one fit; None when neither exists."""
    row = np.nan if box2d is None else float(box2d[3])
    return hints_of(BoxArrays.of([box]), np.array([row]), K, [fit])[0]


def loo_fits(a: BoxArrays, prior: GroundPrior, rel_sd: float | Sequence[float] = 0.07) -> list[GroundFit]:
    """One plane per box of ONE image, fitted on the image's OTHER boxes (the prior alone for a lone
    box); the N leave-one-out fits run vectorised, in blocks that bound the memory."""
    n = len(a)
    rel = np.broadcast_to(np.asarray(rel_sd, dtype=np.float64), (n,))
    block = max(1, LOO_CELLS // n)  # leave-one-out fits per call: memory ~ block x n, whatever n
    fits = []
    for f0 in range(0, n, block):
        use = np.ones((min(block, n - f0), n), dtype=bool)
        use[np.arange(len(use)), f0 + np.arange(len(use))] = False
        fits += fit_ground_many(a, prior, rel, use)
    return fits


def ground_planes(
    boxes: Sequence[Box3D], prior: GroundPrior, rel_sd: float | Sequence[float] = 0.07
) -> list[GroundFit]:
    """The leave-one-out plane of each box of ONE image (for the VLM's ground overlay)."""
    return loo_fits(BoxArrays.of(boxes), prior, rel_sd) if len(boxes) else []


def ground_hints(
    boxes: Sequence[Box3D],
    boxes2d: Sequence[np.ndarray],
    K: np.ndarray,
    image_size: tuple[int, int],
    prior: GroundPrior,
    rel_sd: float | Sequence[float] = 0.07,
) -> list[GroundHint | None]:
    """One leave-one-out ground hint per box of ONE image (None where the plane gives none); the
    N leave-one-out fits run as one vectorised fit."""
    if not len(boxes):
        return []
    a = BoxArrays.of(boxes)
    fits = loo_fits(a, prior, rel_sd)
    rows = np.array(
        [
            np.nan if b2 is None or float(b2[3]) >= image_size[1] - 1.5 else float(b2[3])  # cut: no contact row
            for b2 in boxes2d
        ]
    )
    return hints_of(a, rows, K, fits)


__all__ = [
    "BoxArrays",
    "GroundFit",
    "GroundHint",
    "GroundPrior",
    "angles_of",
    "bottom_points",
    "center_ground_depth",
    "fit_ground",
    "fit_ground_many",
    "ground_depth",
    "ground_hints",
    "ground_planes",
    "hint_from_fit",
    "normal_of",
]

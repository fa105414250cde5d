"""How the detector's outputs encode a 3D box, and back (all numpy, no torch).

Per object, given its image's K and its 2D box b = [x1, y1, x2, y2] (w_b, h_b pixels):

* depth   - t_depth = log z - log(f_y / h_b) - log H_c: the log of the focal-normalised depth
            relative to the category's prior height H_c (z ~ f H / h for an upright object, so
            t_depth is O(0.1) whatever the camera and distance).
* dims    - t_dims = log([w, h, l] / prior_c): log-ratio to the category's median dimensions.
* rotation- the object's "down" axis g = R[:, 1] in the camera frame (3 numbers; the camera's
            pitch/roll w.r.t. the floor or table), and the ALLOCENTRIC yaw alpha about g,
            measured from the camera ray through the box centre (so the same appearance gives the
            same alpha anywhere in the image). Encoded as (sin 2 alpha, cos 2 alpha): a cuboid is
            the same box after a half turn about its up axis, so alpha is only defined mod pi.
* centre  - the 3D centre projects to the 2D box centre plus an offset (du, dv) in box units;
            the centre is back-projected through that pixel at the predicted depth with the
            image's own K.

`encode_targets` turns GT boxes into these targets; `decode_boxes` turns network outputs into
Box3D. Both are exact inverses (tests check the round trip).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.box import Box3D

EPS = 1e-9


def ray_frame(center: np.ndarray, down: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e_side, e_fwd): unit vectors spanning the plane orthogonal to `down`; e_fwd is the camera
    ray through `center` projected onto that plane, e_side = down x e_fwd (points right)."""
    g = down / max(np.linalg.norm(down), EPS)
    r = center / max(np.linalg.norm(center), EPS)
    fwd = r - np.dot(r, g) * g
    if np.linalg.norm(fwd) < 1e-6:  # looking straight along the down axis: use the optical axis
        z = np.array([0.0, 0.0, 1.0])
        fwd = z - np.dot(z, g) * g
    fwd = fwd / np.linalg.norm(fwd)
    return np.cross(g, fwd), fwd


def allocentric_yaw(R: np.ndarray, center: np.ndarray) -> float:
    """alpha of a rotation: angle of the local x axis from e_side towards e_fwd, about R[:, 1]."""
    side, fwd = ray_frame(center, R[:, 1])
    x = R[:, 0]
    return float(np.arctan2(np.dot(x, fwd), np.dot(x, side)))


def rotation_from(down: np.ndarray, alpha: float, center: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) with down axis `down` and allocentric yaw alpha at `center`."""
    g = down / max(np.linalg.norm(down), EPS)
    side, fwd = ray_frame(center, g)
    x = np.cos(alpha) * side + np.sin(alpha) * fwd
    return np.stack([x, g, np.cross(x, g)], axis=1)


@dataclass
class Priors:
    """Per-category median dimensions [w, h, l] (metres) and a fallback for unknown classes."""

    names: list[str]
    dims: np.ndarray  # (C, 3)
    fallback: np.ndarray  # (3,)

    def index(self, name: str) -> int:
        """Category index; len(names) = the 'unknown' row."""
        try:
            return self.names.index(name)
        except ValueError:
            return len(self.names)

    def of(self, idx: np.ndarray) -> np.ndarray:
        """Prior dims (N, 3) of category indices (N,)."""
        table = np.concatenate([self.dims, self.fallback[None]], axis=0)  # (C + 1, 3)
        return table[np.asarray(idx, dtype=np.int64)]

    def to_dict(self) -> dict:
        return {"names": list(self.names), "dims": self.dims.tolist(), "fallback": self.fallback.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Priors:
        return cls(
            list(d["names"]),
            np.asarray(d["dims"], dtype=np.float64).reshape(-1, 3),
            np.asarray(d["fallback"], dtype=np.float64),
        )


def fit_priors(names: list[str], dims: np.ndarray, min_count: int = 1) -> Priors:
    """Median dims per category (categories with >= min_count objects), fallback = global median."""
    names = np.asarray(names, dtype=object)
    keep = sorted(n for n in set(names.tolist()) if (names == n).sum() >= min_count)
    table = np.array([np.median(dims[names == n], axis=0) for n in keep]).reshape(-1, 3)
    return Priors(keep, table, np.median(dims, axis=0) if len(dims) else np.ones(3))


def box_geometry(box2d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 2) and sizes (N, 2) of xyxy boxes (N, 4)."""
    b = np.asarray(box2d, dtype=np.float64).reshape(-1, 4)
    return (b[:, :2] + b[:, 2:]) / 2.0, np.maximum(b[:, 2:] - b[:, :2], 1.0)


def depth_baseline(K: np.ndarray, box2d: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """log(f_y / h_b) + log H_c (N,): the depth a prior-height upright object of that 2D height has."""
    _, size = box_geometry(box2d)
    return np.log(K[:, 1, 1] / size[:, 1]) + np.log(prior[:, 1])


def box_targets(center: np.ndarray, K: np.ndarray, box2d: np.ndarray, prior: np.ndarray) -> dict[str, np.ndarray]:
    """The targets that depend on the 2D box (it is jittered in training): t_depth (N,), offset (N, 2)."""
    uvw = np.einsum("nij,nj->ni", K, center)
    uv = uvw[:, :2] / uvw[:, 2:3]  # (N, 2) projected 3D centre
    c2d, size = box_geometry(box2d)
    return {"depth": np.log(center[:, 2]) - depth_baseline(K, box2d, prior), "offset": (uv - c2d) / size}


def encode_targets(boxes: list[Box3D], K: np.ndarray, box2d: np.ndarray, prior: np.ndarray) -> dict[str, np.ndarray]:
    """Training targets of GT boxes (N) given their K (N, 3, 3), 2D boxes (N, 4), prior dims (N, 3);
    also returns the GT centres (N, 3) under "center" for `box_targets` of jittered boxes."""
    center = np.array([b.center for b in boxes]).reshape(-1, 3)
    dims = np.array([b.dims for b in boxes]).reshape(-1, 3)
    R = np.array([b.R for b in boxes]).reshape(-1, 3, 3)
    alpha = np.array([allocentric_yaw(R[i], center[i]) for i in range(len(boxes))])
    return {
        "dims": np.log(dims / prior),
        "rot": np.stack([np.sin(2 * alpha), np.cos(2 * alpha)], axis=1),
        "down": R[:, :, 1],
        "center": center,
        **box_targets(center, K, box2d, prior),
    }


def decode_boxes(out: dict[str, np.ndarray], K: np.ndarray, box2d: np.ndarray, prior: np.ndarray) -> list[Box3D]:
    """Boxes from outputs: depth (N,), dims (N, 3), rot (N, 2), down (N, 3), offset (N, 2)."""
    z = np.exp(out["depth"] + depth_baseline(K, box2d, prior))  # (N,)
    dims = prior * np.exp(out["dims"])  # (N, 3)
    c2d, size = box_geometry(box2d)
    uv = c2d + out["offset"] * size  # (N, 2)
    rays = np.einsum("nij,nj->ni", np.linalg.inv(K), np.concatenate([uv, np.ones((len(uv), 1))], axis=1))
    center = rays * (z / rays[:, 2])[:, None]  # (N, 3)
    alpha = 0.5 * np.arctan2(out["rot"][:, 0], out["rot"][:, 1])
    return [Box3D(center[i], dims[i], rotation_from(out["down"][i], alpha[i], center[i])) for i in range(len(z))]


__all__ = [
    "Priors",
    "allocentric_yaw",
    "box_geometry",
    "decode_boxes",
    "depth_baseline",
    "encode_targets",
    "box_targets",
    "fit_priors",
    "ray_frame",
    "rotation_from",
]

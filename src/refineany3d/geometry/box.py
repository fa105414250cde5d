"""3D boxes in the Omni3D camera frame, with the Omni3D / pytorch3d corner order.

A box is `center_cam` (3, the geometric centre, metres), `dimensions` [w, h, l] and `R_cam`
(3x3, object -> camera). Local axes: x spans l, y spans h, z spans w. Corner i is
R @ LOCAL_SIGNS[i] * [l, h, w] / 2 + center (see docs/coordinates.md for the diagram).

Depth d is the centre's z; s_obj = (w + h + l) / 3 is the object scale that action magnitudes
multiply. `with_depth` moves the box along its camera ray: centre scaled by d'/d, so the
projected centre stays on the same pixel, and dimensions and rotation are untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GeometryError

# Signs of (x, y, z) of each corner in units of (l/2, h/2, w/2); Omni3D get_cuboid_verts order,
# identical to pytorch3d's unit box [0,0,0],[1,0,0],[1,1,0],[0,1,0],[0,0,1],[1,0,1],[1,1,1],[0,1,1].
LOCAL_SIGNS = np.array(
    [
        [-1, -1, -1],
        [+1, -1, -1],
        [+1, +1, -1],
        [-1, +1, -1],
        [-1, -1, +1],
        [+1, -1, +1],
        [+1, +1, +1],
        [-1, +1, +1],
    ],
    dtype=np.float64,
)  # (8, 3)

# The 12 edges of the cuboid as corner index pairs: face z-, face z+, then the 4 connectors.
EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]],
    dtype=np.int64,
)  # (12, 2)

# The heading face (local +x, the +l/2 end: the front of a car for KITTI's ry convention).
HEADING_FACE = np.array([1, 2, 6, 5], dtype=np.int64)

ROTATION_ATOL = 1e-3


def cuboid_corners(center: np.ndarray, dims_whl: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Corners (N, 8, 3) of N boxes from centres (N, 3), [w, h, l] (N, 3) and R (N, 3, 3)."""
    center = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    dims = np.asarray(dims_whl, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    half_lhw = dims[:, [2, 1, 0]] / 2.0  # (N, 3) as local (x, y, z) = (l, h, w)
    local = LOCAL_SIGNS[None] * half_lhw[:, None, :]  # (N, 8, 3)
    return np.einsum("nij,nkj->nki", R, local) + center[:, None, :]  # (N, 8, 3)


def rotation_y(ry: float | np.ndarray) -> np.ndarray:
    """KITTI's R_y(ry) = [[cos, 0, sin], [0, 1, 0], [-sin, 0, cos]]; (3, 3) or (N, 3, 3)."""
    ry = np.asarray(ry, dtype=np.float64)
    c, s = np.cos(ry), np.sin(ry)
    z, o = np.zeros_like(ry), np.ones_like(ry)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def yaw_of(R: np.ndarray) -> float:
    """Heading of the local x axis in the camera x-z plane (KITTI ry), robust to pitch/roll."""
    R = np.asarray(R, dtype=np.float64)
    return float(np.arctan2(-R[2, 0], R[0, 0]))


def check_rotation(R: np.ndarray, atol: float = ROTATION_ATOL) -> None:
    """Raise GeometryError unless R is a finite proper rotation (R^T R = I, det = +1)."""
    if R.shape != (3, 3):
        raise GeometryError(f"R must be 3x3, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise GeometryError(f"R has NaN/inf entries: {R.tolist()}")
    if not np.allclose(R.T @ R, np.eye(3), atol=atol) or np.linalg.det(R) < 0:
        raise GeometryError(f"R is not a rotation (R^T R != I or det < 0): {np.round(R, 4).tolist()}")


@dataclass(frozen=True)
class Box3D:
    """One 3D box: centre (3,), dimensions [w, h, l] (3,), R_cam (3, 3), camera frame."""

    center: np.ndarray
    dims: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        center = np.asarray(self.center, dtype=np.float64).reshape(3)
        dims = np.asarray(self.dims, dtype=np.float64).reshape(3)
        R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        if not np.all(np.isfinite(center)):
            raise GeometryError(f"center has NaN/inf: {center.tolist()}")
        if not np.all(np.isfinite(dims)) or np.any(dims <= 0):
            raise GeometryError(f"dimensions [w, h, l] must be positive and finite, got {dims.tolist()}")
        check_rotation(R)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "R", R)

    @property
    def depth(self) -> float:
        """Object depth d = centre z (metres)."""
        return float(self.center[2])

    @property
    def s_obj(self) -> float:
        """Object scale (w + h + l) / 3, the unit of the action magnitudes."""
        return float(self.dims.mean())

    @property
    def volume(self) -> float:
        return float(np.prod(self.dims))

    def corners(self) -> np.ndarray:
        """Corners (8, 3) in Omni3D / pytorch3d order."""
        return cuboid_corners(self.center, self.dims, self.R)[0]

    def with_depth(self, new_depth: float) -> Box3D:
        """The same box moved along its camera ray to depth new_depth (x, y scaled by d'/d)."""
        if self.depth <= 0:
            raise GeometryError(f"cannot move a box along its ray when its depth is {self.depth} <= 0")
        if not np.isfinite(new_depth) or new_depth <= 0:
            raise GeometryError(f"new depth must be positive and finite, got {new_depth!r}")
        return self._moved(self.center * (new_depth / self.depth))

    def _moved(self, center: np.ndarray) -> Box3D:
        """This box with a new (finite) centre; dims and R were validated when it was built, so the
        refinement loop's every step does not pay the rotation check again."""
        box = object.__new__(type(self))
        object.__setattr__(box, "center", np.asarray(center, dtype=np.float64).reshape(3))
        object.__setattr__(box, "dims", self.dims)
        object.__setattr__(box, "R", self.R)
        return box

    def shifted_depth(self, delta: float) -> Box3D:
        """Ray move by delta metres of depth (positive = farther)."""
        return self.with_depth(self.depth + delta)

    def is_behind(self, near: float = 0.0) -> bool:
        """True if any corner has z <= near (Omni3D's behind_camera)."""
        return bool(np.any(self.corners()[:, 2] <= near))

    def to_json(self) -> dict:
        """The Omni3D annotation fields of this box."""
        return {
            "center_cam": self.center.tolist(),
            "dimensions": self.dims.tolist(),
            "R_cam": self.R.tolist(),
            "bbox3D_cam": self.corners().tolist(),
        }

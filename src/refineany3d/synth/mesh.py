"""Triangle meshes from primitives (box, hexahedron, cylinder/frustum, ellipsoid, quad).

Builders work in a *design frame* that is convenient to think in: x forward (the object's front,
local +x of the Omni3D box), y UP, z to the side; the object stands on y = 0. `MeshBuilder.build`
turns it into the Omni3D object frame (x = length, y = height pointing DOWN, z = width) by a
rotation of pi about x, (x, y, z) -> (x, -y, -z), a proper rotation, so R_cam stays a rotation.

Every vertex carries 8 floats: position (3), normal (3), texture coordinate (2, metres). Texture
coordinates are planar per triangle: the two design axes orthogonal to the triangle's dominant
normal axis, so any primitive is textured without a hand-made UV map. A mesh also records one
material id per triangle (an index into the scene's `Materials`).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache

import numpy as np

VERT_DIM = 8  # x, y, z, nx, ny, nz, u, v

# Omni3D corner order (see geometry.box.LOCAL_SIGNS); the 6 faces as corner quads.
HEXA_SIGNS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)  # (8, 3)
HEXA_FACES = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [3, 2, 6, 7], [0, 3, 7, 4], [1, 2, 6, 5]])
DESIGN_TO_LOCAL = np.diag([1.0, -1.0, -1.0])  # design (y up) -> Omni3D local (y down)


def _outward_triangles() -> np.ndarray:
    """Corner indices (12, 3) of the hexahedron's triangles, wound outward for the corner order
    above; valid for every convex hexahedron with that order and handedness (boxes, tapers)."""
    tris = []
    for f in HEXA_FACES:
        q = HEXA_SIGNS[f]
        if np.dot(np.cross(q[1] - q[0], q[2] - q[0]), q.mean(0)) < 0:
            f = f[::-1]
        tris += [f[[0, 1, 2]], f[[0, 2, 3]]]
    return np.array(tris)


HEXA_TRIS = _outward_triangles()  # (12, 3)


@dataclass
class Mesh:
    """Triangles with per-vertex attributes and a material per triangle."""

    verts: np.ndarray  # (T, 3, 8) float64
    mats: np.ndarray  # (T,) int32

    @property
    def n_tris(self) -> int:
        return int(len(self.mats))

    def positions(self) -> np.ndarray:
        return self.verts[:, :, :3]  # (T, 3, 3)

    def transformed(self, R: np.ndarray, t: np.ndarray) -> Mesh:
        """Positions R p + t and normals R n; texture coordinates are kept."""
        v = self.verts.copy()
        v[:, :, :3] = self.verts[:, :, :3] @ R.T + t
        v[:, :, 3:6] = self.verts[:, :, 3:6] @ R.T
        return Mesh(v, self.mats)

    @staticmethod
    def concat(meshes: list[Mesh]) -> Mesh:
        meshes = [m for m in meshes if m.n_tris]
        if not meshes:
            return Mesh(np.zeros((0, 3, VERT_DIM)), np.zeros(0, np.int32))
        return Mesh(np.concatenate([m.verts for m in meshes]), np.concatenate([m.mats for m in meshes]))


def planar_uv(pos: np.ndarray, face_normal: np.ndarray) -> np.ndarray:
    """Texture coordinates (n, 3, 2): per triangle, the two axes orthogonal to its dominant normal axis."""
    axis = np.abs(face_normal).argmax(axis=1)  # (n,)
    pick = np.array([[2, 1], [0, 2], [0, 1]])[axis]  # normal x -> (z, y); y -> (x, z); z -> (x, y)
    return np.take_along_axis(pos, pick[:, None, :], axis=2)  # (n, 3, 2)


def face_normals(pos: np.ndarray) -> np.ndarray:
    """Unit normals (n, 3) of triangles (n, 3, 3) from their winding (explicit cross product:
    np.cross is slow for many small calls)."""
    a = pos[:, 1] - pos[:, 0]
    c = pos[:, 2] - pos[:, 0]
    n = np.stack(
        [
            a[:, 1] * c[:, 2] - a[:, 2] * c[:, 1],
            a[:, 2] * c[:, 0] - a[:, 0] * c[:, 2],
            a[:, 0] * c[:, 1] - a[:, 1] * c[:, 0],
        ],
        axis=1,
    )
    return n / np.maximum(np.sqrt((n * n).sum(axis=1, keepdims=True)), 1e-12)


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def axis_rotation(axis: str) -> np.ndarray:
    """Rotation taking +y to the named axis ('x', 'y' or 'z'); proper, no mirror."""
    if axis == "y":
        return np.eye(3)
    if axis == "z":
        return np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # R_x(+90 deg): y -> z
    if axis == "x":
        return np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # R_z(-90 deg): y -> x
    raise ValueError(f"axis must be x, y or z, got {axis!r}")


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0], [0, 0, 1]])


@cache
def cylinder_template(seg: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Unit ring (seg, 3) in the xz plane, side triangle indices (2 seg, 3) into [lo ring, hi ring],
    and cap fan indices (seg, 3) for the lo and hi caps into [lo, hi, lo centre, hi centre]."""
    a = np.linspace(0.0, 2 * np.pi, seg + 1)[:-1]
    ring = np.stack([np.cos(a), np.zeros(seg), np.sin(a)], 1)
    i = np.arange(seg)
    j = (i + 1) % seg
    side = np.concatenate([np.stack([i, seg + i, seg + j], 1), np.stack([i, seg + j, j], 1)])
    caps = (np.stack([np.full(seg, 2 * seg), i, j], 1), np.stack([np.full(seg, 2 * seg + 1), seg + i, seg + j], 1))
    return ring, side, caps


@cache
def sphere_template(seg: int, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit-sphere vertices (V, 3) on a (rings+1) x (seg+1) latitude/longitude grid and the
    triangle indices (T, 3) of its quads, without the degenerate slivers at the poles."""
    th = np.linspace(0, np.pi, rings + 1)[:, None]
    ph = np.linspace(0, 2 * np.pi, seg + 1)[None, :]
    unit = np.stack([np.sin(th) * np.cos(ph), np.repeat(np.cos(th), seg + 1, 1), np.sin(th) * np.sin(ph)], -1)
    idx = np.arange((rings + 1) * (seg + 1)).reshape(rings + 1, seg + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    v = unit.reshape(-1, 3)
    area = np.linalg.norm(np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]]), axis=1)
    return v, tris[area > 1e-9]


class MeshBuilder:
    """Collects primitives in the design frame under a stack of rigid transforms."""

    def __init__(self) -> None:
        self._verts: list[np.ndarray] = []
        self._mats: list[np.ndarray] = []
        self._R = np.eye(3)
        self._t = np.zeros(3)

    @contextmanager
    def frame(self, R: np.ndarray | None = None, t=(0.0, 0.0, 0.0)):
        """Geometry added inside is mapped by p -> R p + t (composed with the enclosing frames)."""
        R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
        saved = self._R, self._t
        self._R, self._t = saved[0] @ R, saved[0] @ np.asarray(t, dtype=np.float64) + saved[1]
        try:
            yield self
        finally:
            self._R, self._t = saved

    def add(self, pos: np.ndarray, nrm: np.ndarray | None, mat: int) -> None:
        """Triangles pos (n, 3, 3) with vertex normals nrm (n, 3, 3) (None = flat) in the current
        frame. Flat normals and texture coordinates are computed once for all triangles in build."""
        v = np.full(pos.shape[:2] + (VERT_DIM,), np.nan)
        v[:, :, :3] = pos @ self._R.T + self._t
        if nrm is not None:
            v[:, :, 3:6] = nrm @ self._R.T
        self._verts.append(v)
        self._mats.append(np.full(len(pos), mat, np.int32))

    def hexa(self, corners: np.ndarray, mat: int) -> None:
        """A convex hexahedron from 8 corners in Omni3D order (box-like handedness), flat shaded."""
        self.add(np.asarray(corners, dtype=np.float64)[HEXA_TRIS], None, mat)

    def box(self, lo, hi, mat: int) -> None:
        """Axis-aligned box between corners lo and hi (design frame)."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        self.hexa((lo + hi) / 2 + HEXA_SIGNS * (hi - lo) / 2, mat)

    def tapered_box(self, lo, hi, top_lo_xz, top_hi_xz, mat: int) -> None:
        """Box from y = lo[1] to hi[1] whose top face spans top_lo_xz..top_hi_xz in (x, z)."""
        x0, y0, z0 = lo
        x1, y1, z1 = hi
        (tx0, tz0), (tx1, tz1) = top_lo_xz, top_hi_xz
        corners = np.array(
            [
                [x0, y0, z0],
                [x1, y0, z0],
                [tx1, y1, tz0],
                [tx0, y1, tz0],
                [x0, y0, z1],
                [x1, y0, z1],
                [tx1, y1, tz1],
                [tx0, y1, tz1],
            ]
        )
        self.hexa(corners, mat)

    def cylinder(
        self,
        centre,
        axis: str,
        length: float,
        r0: float,
        r1: float | None,
        mat: int,
        cap_mat: int | None = None,
        seg: int = 12,
        caps: bool = True,
    ) -> None:
        """Cylinder or frustum centred at `centre` along `axis`, radius r0 at the -axis end and r1
        at the +axis end; smooth side normals, flat caps (cap_mat defaults to mat)."""
        r1 = r0 if r1 is None else r1
        ring, side_idx, cap_idx = cylinder_template(seg)
        lo = ring * r0 + [0.0, -length / 2, 0.0]  # (seg, 3)
        hi = ring * r1 + [0.0, length / 2, 0.0]
        n = ring + [0.0, (r0 - r1) / max(length, 1e-9), 0.0]
        n /= np.sqrt((n * n).sum(axis=1, keepdims=True))
        with self.frame(axis_rotation(axis), np.asarray(centre, dtype=np.float64)):
            self.add(np.concatenate([lo, hi])[side_idx], np.concatenate([n, n])[side_idx], mat)
            if caps:
                cm = mat if cap_mat is None else cap_mat
                pts = np.concatenate([lo, hi, [[0.0, -length / 2, 0.0], [0.0, length / 2, 0.0]]])
                keep = [r > 1e-9 for r in (r0, r1)]
                idx = np.concatenate([cap_idx[k] for k in range(2) if keep[k]]) if any(keep) else None
                if idx is not None:
                    self.add(pts[idx], None, cm)

    def ellipsoid(self, centre, radii, mat: int, seg: int = 10, rings: int = 6) -> None:
        """UV ellipsoid with smooth normals; rings latitude bands, seg longitude slices."""
        unit, tri_idx = sphere_template(seg, rings)
        r = np.asarray(radii, dtype=np.float64)
        p = unit * r + np.asarray(centre, dtype=np.float64)
        n = unit / r
        n /= np.maximum(np.sqrt((n * n).sum(axis=1, keepdims=True)), 1e-12)
        self.add(p[tri_idx], n[tri_idx], mat)

    def quad(self, corners4, mat: int) -> None:
        """A planar quad (4, 3) as two flat triangles (both sides are lit: the shader is two-sided)."""
        q = np.asarray(corners4, dtype=np.float64)
        self.add(np.array([q[[0, 1, 2]], q[[0, 2, 3]]]), None, mat)

    def build(self, to_local: bool = True) -> Mesh:
        """The mesh; with to_local, rotated from the design frame into the Omni3D object frame."""
        if not self._verts:
            return Mesh(np.zeros((0, 3, VERT_DIM)), np.zeros(0, np.int32))
        v = np.concatenate(self._verts)  # (T, 3, 8)
        fn = face_normals(v[:, :, :3])  # (T, 3)
        flat = np.isnan(v[:, 0, 3])
        v[flat, :, 3:6] = fn[flat, None, :]
        v[:, :, 6:] = planar_uv(v[:, :, :3], fn)
        mesh = Mesh(v, np.concatenate(self._mats))
        return mesh.transformed(DESIGN_TO_LOCAL, np.zeros(3)) if to_local else mesh


def tight_extent(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) and size (3,) of the axis-aligned box around all vertices. Triangles are
    planar, so this is exactly the tightest local-axis box around the surface."""
    p = mesh.positions().reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    return (lo + hi) / 2, hi - lo

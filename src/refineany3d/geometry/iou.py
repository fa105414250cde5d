"""Exact IoUs: rotated 3D boxes (Omni3D / pytorch3d corners), KITTI boxes (BEV, 3D) and 2D boxes.

3D boxes (`box3d_iou`, same semantics as pytorch3d.ops.box3d_overlap)
--------------------------------------------------------------------
A box is given by its 8 corners (N, 8, 3) in the Omni3D / pytorch3d order: local corner signs in
units of (L/2, H/2, W/2) are v0(-,-,-) v1(+,-,-) v2(+,+,-) v3(-,+,-) v4(-,-,+) v5(+,-,+)
v6(+,+,+) v7(-,+,+), camera corner = R @ local + centre. Faces are FACES below (0-1-2-3,
4-5-6-7, 0-1-5-4, 3-2-6-7, 0-3-7-4, 1-2-6-5). Any convex hexahedron with planar faces works
(pytorch3d's skewed test boxes are frustums), and so does a mirrored box (det R < 0): outward
normals are oriented away from the box centroid, never taken from the winding.

Per box, once: for each face the unit outward normal n and offset d of its plane (n.x = d, from
Newell's normal through the face centre), its area, its planarity deviation, plus the centroid,
bounding radius and volume. A face whose corners leave its plane by more than PLANAR_RTOL x the
box diagonal raises "box i: face k is not planar"; a zero-area face or a zero volume raises too.

Intersection volume V of A and B (divergence theorem): the boundary of A n B is the part of A's
faces inside B plus the part of B's faces inside A. Each part is a face quad clipped by the
other box's 6 half-spaces (Sutherland-Hodgman, at most 10 vertices). A part of area S on a plane
(n, d) adds the cone volume S (d - n.r) / 3 seen from a reference point r (A's centroid); the
sum is V for any r. Pairs whose bounding spheres are apart, or that a face plane separates (all
corners of one box outside a plane of the other), are rejected before any clipping.

Coplanar rule: when a face g of B lies in the plane of a face f of A (normals parallel and the
corners of one face within tolerance of the other's plane), then
  * same outward normal: the shared patch would be counted twice, so f is not clipped by g's
    plane and g is dropped (identical boxes, boxes shifted along one axis: exact);
  * opposite normals: the boxes lie on opposite sides of that plane (touching), V = 0.
The tolerance of a face is COPLANAR_RTOL x its box's diagonal plus twice its own planarity
deviation (inputs rounded to float32 or 4 decimals are not exactly planar); a face whose corners
are all inside a plane up to that tolerance is not clipped by it. Clipping itself is exact
(inside means signed distance <= 0).

KITTI boxes (official devkit evaluate_object.cpp semantics), rows [x, y, z, h, w, l, ry]
------------------------------------------------------------------------------------------
(x, y, z) is the bottom centre in the camera frame (+y down), the box spans y - h .. y. In
bird's-eye view (x, z) a corner at (dx along l, dz along w) is x = cx + cos(ry) dx + sin(ry) dz,
z = cz - sin(ry) dx + cos(ry) dz. BEV IoU is the exact rotated-rectangle IoU; 3D IoU is BEV
intersection x vertical overlap over h w l + h' w' l' - intersection. A box with any size
h, w or l <= 0 (KITTI DontCare rows: -1 sizes, -1000 location) overlaps nothing: IoU 0.

2D boxes [x1, y1, x2, y2]: areas without the +1 of old devkits, 0 when the intersection width
or height is <= 0.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from ..errors import GeometryError

# Corner indices of the 6 faces, pytorch3d order: the two W faces, the two H faces, the two L faces.
FACES = np.array(
    [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [3, 2, 6, 7], [0, 3, 7, 4], [1, 2, 6, 5]],
    dtype=np.int64,
)  # (6, 4)

PLANAR_RTOL = 1e-4  # face corners may leave the face plane by this x the box diagonal
COPLANAR_RTOL = 1e-7  # faces closer than this x the box diagonal count as coplanar
NOISE_FACTOR = 4.0  # tolerances add this x (the box's planarity deviation + input rounding)
PARALLEL_COS = 1.0 - 1e-6  # |cos| of the angle between normals for a coplanar candidate
AREA_RTOL = 1e-10  # a face with area <= this x diagonal^2 is degenerate
CHUNK = 256  # pairs per parallel work item (scratch buffers are allocated per chunk)

# Per-face record of a 3D box: nx, ny, nz, d, tolerance, area.
_NX, _NY, _NZ, _D, _TOL, _AREA = 0, 1, 2, 3, 4, 5
# Per-box record of a 3D box: centroid x, y, z, bounding radius, volume.
_CX, _CY, _CZ, _RAD, _VOL = 0, 1, 2, 3, 4

# Error codes of the per-box precomputation.
_OK, _NOT_PLANAR, _ZERO_AREA, _ZERO_VOLUME = 0, 1, 2, 3


# --------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------


def _as_rows(x: np.ndarray, name: str, tail: tuple[int, ...], what: str) -> np.ndarray:
    """float64 C-contiguous array of shape (N, *tail); ValueError on other shapes or NaN/inf.

    An empty input of any shape (e.g. `[]`) is read as zero boxes.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0,) + tail, dtype=np.float64)
    if arr.ndim != len(tail) + 1 or arr.shape[1:] != tail:
        want = ", ".join(["N"] + [str(t) for t in tail])
        raise GeometryError(f"{name} must be {what} of shape ({want}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise GeometryError(f"{name}: box {bad} has NaN/inf values")
    return np.ascontiguousarray(arr)


def _as_corners(x: np.ndarray, name: str) -> np.ndarray:
    return _as_rows(x, name, (8, 3), "box corners")  # (N, 8, 3)


def _as_kitti(x: np.ndarray, name: str) -> np.ndarray:
    return _as_rows(x, name, (7,), "KITTI boxes [x, y, z, h, w, l, ry]")  # (N, 7)


def _as_xyxy(x: np.ndarray, name: str) -> np.ndarray:
    return _as_rows(x, name, (4,), "2D boxes [x1, y1, x2, y2]")  # (N, 4)


# --------------------------------------------------------------------------------------------
# 3D boxes: per-box precomputation
# --------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False, error_model="numpy")
def _quad_area(pts, n, nx, ny, nz):
    """Area of the convex polygon pts[:n] (any winding) lying in a plane of unit normal (nx, ny, nz)."""
    x0, y0, z0 = pts[0, 0], pts[0, 1], pts[0, 2]
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for i in range(1, n - 1):
        ax, ay, az = pts[i, 0] - x0, pts[i, 1] - y0, pts[i, 2] - z0
        bx, by, bz = pts[i + 1, 0] - x0, pts[i + 1, 1] - y0, pts[i + 1, 2] - z0
        sx += ay * bz - az * by
        sy += az * bx - ax * bz
        sz += ax * by - ay * bx
    return 0.5 * abs(sx * nx + sy * ny + sz * nz)


@njit(cache=True, fastmath=False, error_model="numpy")
def _cone_height(face, cx, cy, cz):
    """Signed distance d - n.r from point r to a face plane; the same expression everywhere, so
    the volume of a box and the intersection of the box with itself agree to the last bit."""
    return face[_D] - (face[_NX] * cx + face[_NY] * cy + face[_NZ] * cz)


@njit(cache=True, fastmath=False, error_model="numpy")
def _fill_face(corner, f, cx, cy, cz, diag, noise, quad, out):
    """Plane, area and planarity deviation (in the tolerance slot) of face f of one box
    (corner (8, 3)) into out (6,); returns an error code."""
    nx = ny = nz = 0.0
    fx = fy = fz = 0.0
    for k in range(4):  # Newell's normal and the face centre
        p = corner[FACES[f, k]]
        q = corner[FACES[f, (k + 1) % 4]]
        nx += (p[1] - q[1]) * (p[2] + q[2])
        ny += (p[2] - q[2]) * (p[0] + q[0])
        nz += (p[0] - q[0]) * (p[1] + q[1])
        fx += 0.25 * p[0]
        fy += 0.25 * p[1]
        fz += 0.25 * p[2]
        quad[k, 0], quad[k, 1], quad[k, 2] = p[0], p[1], p[2]
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if not length > 2.0 * AREA_RTOL * diag * diag:
        return _ZERO_AREA
    if nx * (fx - cx) + ny * (fy - cy) + nz * (fz - cz) < 0.0:
        length = -length  # orient away from the centroid
    nx, ny, nz = nx / length, ny / length, nz / length
    d = nx * fx + ny * fy + nz * fz
    dev = 0.0
    for k in range(4):
        dev = max(dev, abs(nx * quad[k, 0] + ny * quad[k, 1] + nz * quad[k, 2] - d))
    if dev > PLANAR_RTOL * diag + NOISE_FACTOR * noise:
        return _NOT_PLANAR
    out[_NX], out[_NY], out[_NZ], out[_D] = nx, ny, nz, d
    out[_TOL] = dev
    out[_AREA] = _quad_area(quad, 4, nx, ny, nz)
    return _OK


@njit(cache=True, fastmath=False, error_model="numpy")
def _prepare_box(c, noise, faces, meta, status, quad):
    """Faces (6, 6), meta (5,) and status (2,) = (error code, face) of one box c (8, 3) whose
    coordinates carry a rounding error up to about `noise`."""
    cx, cy, cz = c[:, 0].mean(), c[:, 1].mean(), c[:, 2].mean()
    rad = 0.0
    for k in range(8):
        rad = max(rad, np.sqrt((c[k, 0] - cx) ** 2 + (c[k, 1] - cy) ** 2 + (c[k, 2] - cz) ** 2))
    status[0], status[1] = _OK, -1
    vol, dev = 0.0, 0.0
    for f in range(6):
        code = _fill_face(c, f, cx, cy, cz, 2.0 * rad, noise, quad, faces[f])
        if code != _OK:
            status[0], status[1] = code, f
            break
        vol += faces[f, _AREA] * _cone_height(faces[f], cx, cy, cz)
        dev = max(dev, faces[f, _TOL])
    vol = vol / 3.0
    faces[:, _TOL] = COPLANAR_RTOL * 2.0 * rad + NOISE_FACTOR * (dev + noise)
    if status[0] == _OK and not vol > AREA_RTOL * (2.0 * rad) ** 3:
        status[0] = _ZERO_VOLUME
    meta[_CX], meta[_CY], meta[_CZ], meta[_RAD], meta[_VOL] = cx, cy, cz, rad, vol


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _prepare_boxes(corners, noise, faces, meta, status):
    """Fill faces (N, 6, 6), meta (N, 5) and status (N, 2) for corners (N, 8, 3), in parallel."""
    n = corners.shape[0]
    for c in prange((n + CHUNK - 1) // CHUNK):
        quad = np.empty((4, 3))
        for i in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            _prepare_box(corners[i], noise[i], faces[i], meta[i], status[i], quad)


def _input_precision(x: np.ndarray) -> float:
    """Machine epsilon of the caller's dtype: float32 corners are only planar to ~1e-7 x |x|."""
    dtype = getattr(x, "dtype", np.dtype(np.float64))
    eps64 = float(np.finfo(np.float64).eps)
    return max(float(np.finfo(dtype).eps), eps64) if np.issubdtype(dtype, np.floating) else eps64


def _prepare(x: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated corners (N, 8, 3) with per-box faces (N, 6, 6) and meta (N, 5).

    Raises ValueError (GeometryError) naming the box and face for bad shapes, NaN/inf,
    non-planar faces and degenerate boxes."""
    corners = _as_corners(x, name)  # (N, 8, 3)
    n = corners.shape[0]
    noise = _input_precision(x) * np.abs(corners).reshape(n, 24).max(axis=1, initial=0.0)  # (N,)
    faces = np.zeros((n, 6, 6))  # (N, 6, 6)
    meta = np.zeros((n, 5))  # (N, 5)
    status = np.zeros((n, 2), dtype=np.int64)  # (N, 2)
    if n:
        _prepare_boxes(corners, noise, faces, meta, status)
    bad = np.flatnonzero(status[:, 0] != _OK)
    if bad.size:
        i = int(bad[0])
        code, f = int(status[i, 0]), int(status[i, 1])
        reason = {
            _NOT_PLANAR: f"face {f} is not planar (tolerance {PLANAR_RTOL:g} x box diagonal)",
            _ZERO_AREA: f"face {f} has zero area (degenerate box)",
            _ZERO_VOLUME: "has zero volume (degenerate box)",
        }[code]
        raise GeometryError(f"{name}: box {i}: {reason}")
    return corners, faces, meta


# --------------------------------------------------------------------------------------------
# 3D boxes: per-pair kernel
# --------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False, error_model="numpy")
def _corner_distances(corner, faces, dist):
    """dist[k, p] = signed distance of corner k to plane p of the other box (> 0 outside).

    Returns True when one plane has all 8 corners strictly outside (a separating plane)."""
    separated = False
    for p in range(6):
        nx, ny, nz, d = faces[p, _NX], faces[p, _NY], faces[p, _NZ], faces[p, _D]
        lo = np.inf
        for k in range(8):
            s = nx * corner[k, 0] + ny * corner[k, 1] + nz * corner[k, 2] - d
            dist[k, p] = s
            lo = min(lo, s)
        if lo > 0.0:
            separated = True
    return separated


@njit(cache=True, fastmath=False, error_model="numpy")
def _face_near_plane(dist, f, p, tol):
    """True if all 4 corners of face f lie within tol of plane p (dist from _corner_distances)."""
    for k in range(4):
        if abs(dist[FACES[f, k], p]) > tol:
            return False
    return True


@njit(cache=True, fastmath=False, error_model="numpy")
def _mark_coplanar(fa, fb, da, db, skip_a, skip_b):
    """Apply the coplanar rule. skip_a[f] = plane of B that face f of A ignores (-1: none);
    skip_b[g] = 6 drops face g of B. Returns True for an opposite-normal (touching) pair."""
    for f in range(6):
        skip_a[f] = -1
        skip_b[f] = -1
    for f in range(6):
        for g in range(6):
            cos = fa[f, _NX] * fb[g, _NX] + fa[f, _NY] * fb[g, _NY] + fa[f, _NZ] * fb[g, _NZ]
            if abs(cos) < PARALLEL_COS:
                continue
            tol = fa[f, _TOL] + fb[g, _TOL]
            if not (_face_near_plane(db, g, f, tol) or _face_near_plane(da, f, g, tol)):
                continue
            if cos < 0.0:
                return True
            skip_a[f] = g
            skip_b[g] = 6
    return False


@njit(cache=True, fastmath=False, error_model="numpy")
def _clip_polygon(src, n, plane, dst, sd):
    """Sutherland-Hodgman: dst[:m] = src[:n] n {x : n.x - d <= 0}; returns m (<= n + 1)."""
    nx, ny, nz, d = plane[_NX], plane[_NY], plane[_NZ], plane[_D]
    for i in range(n):
        sd[i] = nx * src[i, 0] + ny * src[i, 1] + nz * src[i, 2] - d
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        si, sj = sd[i], sd[j]
        if si <= 0.0:
            dst[m, 0], dst[m, 1], dst[m, 2] = src[i, 0], src[i, 1], src[i, 2]
            m += 1
        if (si <= 0.0) != (sj <= 0.0):
            t = si / (si - sj)
            dst[m, 0] = src[i, 0] + t * (src[j, 0] - src[i, 0])
            dst[m, 1] = src[i, 1] + t * (src[j, 1] - src[i, 1])
            dst[m, 2] = src[i, 2] + t * (src[j, 2] - src[i, 2])
            m += 1
    return m


@njit(cache=True, fastmath=False, error_model="numpy")
def _planes_to_clip(dist, f, other, skip):
    """Bit p set: plane p of the other box cuts face f; -1 when one plane has the whole face
    outside. dist (8, 6) holds this box's corner distances to the other box's planes; a plane
    with all 4 face corners inside up to its tolerance (or the coplanar `skip`) does not cut."""
    mask = 0
    for p in range(6):
        if p == skip:
            continue
        lo, hi = np.inf, -np.inf
        for k in range(4):
            s = dist[FACES[f, k], p]
            lo, hi = min(lo, s), max(hi, s)
        if lo > 0.0:
            return -1
        if hi > other[p, _TOL]:
            mask |= 1 << p
    return mask


@njit(cache=True, fastmath=False, error_model="numpy")
def _clipped_face_area(corner, f, face, other, dist, skip, poly, sd):
    """Area of face f (corner (8, 3), face (6,)) inside the other box's half-spaces (6, 6)."""
    mask = _planes_to_clip(dist, f, other, skip)
    if mask <= 0:
        return 0.0 if mask < 0 else face[_AREA]  # bitwise the area used for the box volume
    for k in range(4):
        for a in range(3):
            poly[0, k, a] = corner[FACES[f, k], a]
    cur, n = 0, 4
    for p in range(6):
        if mask & (1 << p):
            n = _clip_polygon(poly[cur], n, other[p], poly[1 - cur], sd)
            cur = 1 - cur
            if n < 3:
                return 0.0
    return _quad_area(poly[cur], n, face[_NX], face[_NY], face[_NZ])


@njit(cache=True, fastmath=False, error_model="numpy")
def _side_volume(corner, faces, other, dist, skip, cx, cy, cz, poly, sd):
    """3 x the cone volume, seen from (cx, cy, cz), of one box's faces clipped by the other box."""
    total = 0.0
    for f in range(6):
        if skip[f] == 6:
            continue
        area = _clipped_face_area(corner, f, faces[f], other, dist, skip[f], poly, sd)
        if area > 0.0:
            total += area * _cone_height(faces[f], cx, cy, cz)
    return total


@njit(cache=True, fastmath=False, error_model="numpy")
def _pair_volume(ca, fa, ma, cb, fb, mb, da, db, skip_a, skip_b, poly, sd):
    """Exact intersection volume of boxes A and B (corners (8, 3), faces (6, 6), meta (5,))."""
    dx, dy, dz = ma[_CX] - mb[_CX], ma[_CY] - mb[_CY], ma[_CZ] - mb[_CZ]
    reach = ma[_RAD] + mb[_RAD]
    if dx * dx + dy * dy + dz * dz >= reach * reach:
        return 0.0
    if _corner_distances(ca, fb, da) or _corner_distances(cb, fa, db):
        return 0.0
    if _mark_coplanar(fa, fb, da, db, skip_a, skip_b):
        return 0.0
    cx, cy, cz = ma[_CX], ma[_CY], ma[_CZ]
    vol = _side_volume(ca, fa, fb, da, skip_a, cx, cy, cz, poly, sd)
    vol += _side_volume(cb, fb, fa, db, skip_b, cx, cy, cz, poly, sd)
    vol = vol / 3.0
    return max(0.0, min(vol, ma[_VOL], mb[_VOL]))


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _volume_kernel(ca, fa, ma, cb, fb, mb, paired, out):
    """out[k] = intersection volume of pair k: (k // M, k % M), or (k, k) when paired."""
    n_pairs = out.shape[0]
    m = cb.shape[0]
    n_chunks = (n_pairs + CHUNK - 1) // CHUNK
    for c in prange(n_chunks):
        da = np.empty((8, 6))
        db = np.empty((8, 6))
        skip_a = np.empty(6, dtype=np.int64)
        skip_b = np.empty(6, dtype=np.int64)
        poly = np.empty((2, 16, 3))
        sd = np.empty(16)
        for k in range(c * CHUNK, min(n_pairs, (c + 1) * CHUNK)):
            i = k if paired else k // m
            j = k if paired else k - i * m
            out[k] = _pair_volume(ca[i], fa[i], ma[i], cb[j], fb[j], mb[j], da, db, skip_a, skip_b, poly, sd)


# --------------------------------------------------------------------------------------------
# 3D boxes: public API
# --------------------------------------------------------------------------------------------


def box3d_volume(corners: np.ndarray) -> np.ndarray:
    """Volumes (N,) of boxes given by corners (N, 8, 3), by the divergence theorem over the faces
    (exact for any convex hexahedron with planar faces, e.g. frustums)."""
    return _prepare(corners, "corners")[2][:, _VOL].copy()


def _overlap(a: np.ndarray, b: np.ndarray, paired: bool) -> tuple[np.ndarray, np.ndarray]:
    """Intersection volumes and IoUs, flat over pairs, plus the validated inputs' volumes."""
    a, fa, ma = _prepare(a, "boxes a")  # (N, 8, 3), (N, 6, 6), (N, 5)
    b, fb, mb = _prepare(b, "boxes b")  # (M, 8, 3), (M, 6, 6), (M, 5)
    if paired and a.shape[0] != b.shape[0]:
        raise GeometryError(f"paired IoU needs as many boxes in a as in b, got {a.shape[0]} and {b.shape[0]}")
    n_pairs = a.shape[0] if paired else a.shape[0] * b.shape[0]
    inter = np.zeros(n_pairs)  # (K,)
    if n_pairs:
        _volume_kernel(a, fa, ma, b, fb, mb, paired, inter)
    va, vb = ma[:, _VOL], mb[:, _VOL]
    if not paired:
        inter = inter.reshape(a.shape[0], b.shape[0])  # (N, M)
        va, vb = va[:, None], vb[None, :]
    union = va + vb - inter
    return inter, inter / union


def box3d_overlap(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(intersection volume, IoU), both (N, M), of boxes a (N, 8, 3) and b (M, 8, 3), as
    pytorch3d.ops.box3d_overlap returns them (float64 here)."""
    return _overlap(a, b, paired=False)


def box3d_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact 3D IoU (N, M) of arbitrarily rotated boxes a (N, 8, 3) and b (M, 8, 3)."""
    return _overlap(a, b, paired=False)[1]


def box3d_intersection_volume(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact intersection volumes (N, M) of boxes a (N, 8, 3) and b (M, 8, 3)."""
    return _overlap(a, b, paired=False)[0]


def box3d_overlap_paired(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(intersection volume, IoU), both (N,), of the pairs (a[i], b[i]); a, b (N, 8, 3)."""
    return _overlap(a, b, paired=True)


def box3d_iou_paired(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU (N,) of the pairs (a[i], b[i]): the diagonal of box3d_iou without the N x N work."""
    return _overlap(a, b, paired=True)[1]


# --------------------------------------------------------------------------------------------
# KITTI boxes
# --------------------------------------------------------------------------------------------

# KITTI per-box record: BEV centre x, z, bounding radius, valid flag, bottom y, h, BEV area, volume.
_KX, _KZ, _KRAD, _KVALID, _KY, _KH, _KAREA, _KVOL = range(8)


def _kitti_prepare(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """BEV corners (N, 4, 2) and edge half-planes (N, 4, 3) [nx, nz, d] with n.p <= d inside,
    plus the per-box record (N, 8). Boxes with a non-positive size get valid = 0."""
    x, y, z, h, w, l, ry = boxes.T  # each (N,)
    valid = (h > 0) & (w > 0) & (l > 0)
    c, s = np.cos(ry), np.sin(ry)
    sdx = np.array([1.0, -1.0, -1.0, 1.0])  # (4,) signs along l
    sdz = np.array([1.0, 1.0, -1.0, -1.0])  # (4,) signs along w
    dx = sdx[None] * (l / 2)[:, None]  # (N, 4)
    dz = sdz[None] * (w / 2)[:, None]  # (N, 4)
    px = x[:, None] + c[:, None] * dx + s[:, None] * dz  # (N, 4)
    pz = z[:, None] - s[:, None] * dx + c[:, None] * dz  # (N, 4)
    corners = np.stack([px, pz], axis=-1)  # (N, 4, 2)
    lines = _edge_halfplanes(corners, x, z)  # (N, 4, 3)
    meta = np.stack(
        [x, z, 0.5 * np.hypot(l, w), valid.astype(np.float64), y, h, l * w, h * w * l], axis=-1
    )  # (N, 8)
    corners[~valid] = 0.0
    lines[~valid] = 0.0
    return np.ascontiguousarray(corners), np.ascontiguousarray(lines), np.ascontiguousarray(meta)


def _edge_halfplanes(corners: np.ndarray, cx: np.ndarray, cz: np.ndarray) -> np.ndarray:
    """Outward unit normals and offsets (N, 4, 3) of the 4 edges of BEV rectangles (N, 4, 2),
    oriented away from the centre (cx, cz) so the corner winding does not matter."""
    edge = np.roll(corners, -1, axis=1) - corners  # (N, 4, 2)
    normal = np.stack([edge[..., 1], -edge[..., 0]], axis=-1)  # (N, 4, 2)
    length = np.linalg.norm(normal, axis=-1, keepdims=True)  # (N, 4, 1)
    normal = normal / np.where(length > 0, length, 1.0)
    mid = 0.5 * (corners + np.roll(corners, -1, axis=1))  # (N, 4, 2)
    centre = np.stack([cx, cz], axis=-1)[:, None, :]  # (N, 1, 2)
    flip = np.sum(normal * (mid - centre), axis=-1, keepdims=True) < 0  # (N, 4, 1)
    normal = np.where(flip, -normal, normal)
    d = np.sum(normal * corners, axis=-1, keepdims=True)  # (N, 4, 1)
    return np.concatenate([normal, d], axis=-1)


@njit(cache=True, fastmath=False, error_model="numpy")
def _clip_polygon_2d(src, n, line, dst, sd):
    """Sutherland-Hodgman in 2D: dst[:m] = src[:n] n {p : n.p - d <= 0}; returns m."""
    nx, nz, d = line[0], line[1], line[2]
    for i in range(n):
        sd[i] = nx * src[i, 0] + nz * src[i, 1] - d
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        si, sj = sd[i], sd[j]
        if si <= 0.0:
            dst[m, 0], dst[m, 1] = src[i, 0], src[i, 1]
            m += 1
        if (si <= 0.0) != (sj <= 0.0):
            t = si / (si - sj)
            dst[m, 0] = src[i, 0] + t * (src[j, 0] - src[i, 0])
            dst[m, 1] = src[i, 1] + t * (src[j, 1] - src[i, 1])
            m += 1
    return m


@njit(cache=True, fastmath=False, error_model="numpy")
def _bev_intersection(pa, lb, poly, sd):
    """Exact intersection area of rectangle pa (4, 2) with the half-planes lb (4, 3) of another."""
    for k in range(4):
        poly[0, k, 0], poly[0, k, 1] = pa[k, 0], pa[k, 1]
    cur, n = 0, 4
    for e in range(4):
        n = _clip_polygon_2d(poly[cur], n, lb[e], poly[1 - cur], sd)
        cur = 1 - cur
        if n < 3:
            return 0.0
    q = poly[cur]
    area = 0.0
    for i in range(1, n - 1):
        area += (q[i, 0] - q[0, 0]) * (q[i + 1, 1] - q[0, 1]) - (q[i + 1, 0] - q[0, 0]) * (q[i, 1] - q[0, 1])
    return 0.5 * abs(area)


@njit(cache=True, fastmath=False, error_model="numpy")
def _kitti_pair_iou(pa, ma, lb, mb, three_d, poly, sd):
    """BEV IoU (three_d False) or 3D IoU of one KITTI pair; 0 for an invalid box."""
    if ma[_KVALID] == 0.0 or mb[_KVALID] == 0.0:
        return 0.0
    dx, dz = ma[_KX] - mb[_KX], ma[_KZ] - mb[_KZ]
    reach = ma[_KRAD] + mb[_KRAD]
    if dx * dx + dz * dz >= reach * reach:
        return 0.0
    height = 1.0
    if three_d:
        height = min(ma[_KY], mb[_KY]) - max(ma[_KY] - ma[_KH], mb[_KY] - mb[_KH])
        if height <= 0.0:
            return 0.0
    inter = _bev_intersection(pa, lb, poly, sd) * height
    slot = _KVOL if three_d else _KAREA
    inter = min(inter, ma[slot], mb[slot])
    union = ma[slot] + mb[slot] - inter
    return inter / union if union > 0.0 else 0.0


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _kitti_kernel(pa, ma, lb, mb, three_d, paired, out):
    """out[k] = KITTI IoU of pair k: (k // M, k % M), or (k, k) when paired."""
    n_pairs = out.shape[0]
    m = lb.shape[0]
    n_chunks = (n_pairs + CHUNK - 1) // CHUNK
    for c in prange(n_chunks):
        poly = np.empty((2, 12, 2))
        sd = np.empty(12)
        for k in range(c * CHUNK, min(n_pairs, (c + 1) * CHUNK)):
            i = k if paired else k // m
            j = k if paired else k - i * m
            out[k] = _kitti_pair_iou(pa[i], ma[i], lb[j], mb[j], three_d, poly, sd)


def _kitti_iou(a: np.ndarray, b: np.ndarray, three_d: bool, paired: bool) -> np.ndarray:
    """Validated KITTI IoU, (N, M) or (N,) when paired."""
    a = _as_kitti(a, "boxes a")  # (N, 7)
    b = _as_kitti(b, "boxes b")  # (M, 7)
    if paired and a.shape[0] != b.shape[0]:
        raise GeometryError(f"paired IoU needs as many boxes in a as in b, got {a.shape[0]} and {b.shape[0]}")
    pa, _, ma = _kitti_prepare(a)
    _, lb, mb = _kitti_prepare(b)
    n_pairs = a.shape[0] if paired else a.shape[0] * b.shape[0]
    out = np.zeros(n_pairs)  # (K,)
    if n_pairs:
        _kitti_kernel(pa, ma, lb, mb, three_d, paired, out)
    return out if paired else out.reshape(a.shape[0], b.shape[0])


def kitti_bev_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact bird's-eye-view IoU (N, M) of KITTI boxes a (N, 7) and b (M, 7), [x,y,z,h,w,l,ry]."""
    return _kitti_iou(a, b, three_d=False, paired=False)


def kitti_3d_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """KITTI devkit 3D IoU (N, M): BEV intersection x vertical overlap over the union volume."""
    return _kitti_iou(a, b, three_d=True, paired=False)


def kitti_bev_iou_paired(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BEV IoU (N,) of the pairs (a[i], b[i]); a, b (N, 7)."""
    return _kitti_iou(a, b, three_d=False, paired=True)


def kitti_3d_iou_paired(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """KITTI 3D IoU (N,) of the pairs (a[i], b[i]); a, b (N, 7)."""
    return _kitti_iou(a, b, three_d=True, paired=True)


# --------------------------------------------------------------------------------------------
# 2D boxes
# --------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _iou_2d_kernel(a, b, out):
    """out (N, M) = IoU of [x1, y1, x2, y2] boxes, no +1; 0 for an empty intersection."""
    for i in prange(a.shape[0]):
        ax1, ay1, ax2, ay2 = a[i, 0], a[i, 1], a[i, 2], a[i, 3]
        area_a = (ax2 - ax1) * (ay2 - ay1)
        for j in range(b.shape[0]):
            iw = min(ax2, b[j, 2]) - max(ax1, b[j, 0])
            ih = min(ay2, b[j, 3]) - max(ay1, b[j, 1])
            if iw <= 0.0 or ih <= 0.0:
                out[i, j] = 0.0
                continue
            inter = iw * ih
            union = area_a + (b[j, 2] - b[j, 0]) * (b[j, 3] - b[j, 1]) - inter
            out[i, j] = inter / union if union > 0.0 else 0.0


def iou_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU (N, M) of 2D boxes a (N, 4) and b (M, 4) given as [x1, y1, x2, y2] (no +1)."""
    a = _as_xyxy(a, "boxes a")  # (N, 4)
    b = _as_xyxy(b, "boxes b")  # (M, 4)
    out = np.zeros((a.shape[0], b.shape[0]))  # (N, M)
    if out.size:
        _iou_2d_kernel(a, b, out)
    return out


def num_threads() -> int:
    """Threads the parallel kernels use (numba's setting)."""
    return numba.get_num_threads()

"""Exact IoUs: rotated 3D boxes (Omni3D / pytorch3d corners), KITTI boxes (BEV, 3D) and 2D boxes.

3D boxes (`box3d_iou`, same semantics as pytorch3d.ops.box3d_overlap)
--------------------------------------------------------------------
A box is given by its 8 corners (N, 8, 3) in the Omni3D / pytorch3d order: local corner signs in
units of (L/2, H/2, W/2) are v0(-,-,-) v1(+,-,-) v2(+,+,-) v3(-,+,-) v4(-,-,+) v5(+,-,+)
v6(+,+,+) v7(-,+,+), camera corner = R @ local + centre. Faces are FACES below (0-1-2-3,
4-5-6-7, 0-1-5-4, 3-2-6-7, 0-3-7-4, 1-2-6-5). Any convex hexahedron with planar faces works
(pytorch3d's skewed test boxes are frustums), and so does a mirrored box (det R < 0): outward
normals point away from the box centroid and each face loop is re-wound to turn counter-clockwise
about its outward normal, whatever the input winding.

Per box, once: each face's outward unit normal n and offset d (plane n.x = d, Newell's normal
through the face centre) and winding, the centroid, bounding radius and volume. A face whose
corners leave its plane by more than PLANAR_RTOL x the box diagonal (plus the input's rounding)
raises "box i: face k is not planar"; a zero-area face or a zero volume raises too.

Intersection of A and B: A, as a closed convex polyhedron (outward-wound face loops), is
clipped by B's planes in turn. One clip classifies every vertex once (inside: signed distance
<= 0) and cuts each face loop (Sutherland-Hodgman); every cut loop gains an edge from the point
where it leaves the half-space to the point where it re-enters. Edge points are interpolated
from the inside end, so the two faces sharing an edge compute the same bits, and the cap face
on the plane is built by chaining these new edges (reversed) end to end. Each cut edge is thus
used once by a face and once, backwards, by the cap: the polyhedron stays closed even when the
plane grazes a face and noisy corners (float32 input, faces planar to 1e-5 only) put its
vertices on both sides, so errors stay at the size of that noise. The volume is the
divergence-theorem sum of signed tetrahedra (r, v0, vi, vi+1) over the fan triangles of all
loops, r = A's centroid. Early exits: bounding spheres apart, a face plane of one box with all
corners of the other outside it (separated: 0), all corners of one box inside the other up to
the tolerance (nested: the smaller volume, exactly).

Coplanar rule: a plane of B is skipped when every vertex of the current polyhedron lies inside it
up to the pair tolerance. A face of B lying in the plane of a face of A with the same outward
normal is such a plane, so the shared patch is A's face, counted once (identical boxes give IoU
1 bit for bit; boxes shifted along one axis are exact). When every vertex lies outside it up to
the tolerance, B touches A from the other side of a common plane (opposite normals): V = 0. The
tolerance of a box is COPLANAR_RTOL x its diagonal + NOISE_FACTOR x (its largest face planarity
deviation + the input dtype's epsilon x its largest |coordinate|); a pair uses the sum of both.

KITTI boxes (official devkit evaluate_object.cpp semantics), rows [x, y, z, h, w, l, ry]
------------------------------------------------------------------------------------------
(x, y, z) is the bottom centre in the camera frame (+y down), the box spans y - h .. y. In
bird's-eye view (x, z) a corner at (dx along l, dz along w) is x = cx + cos(ry) dx + sin(ry) dz,
z = cz - sin(ry) dx + cos(ry) dz. BEV IoU is the exact rotated-rectangle IoU (one rectangle
clipped by the other's 4 edges); 3D IoU is BEV intersection x vertical overlap over
h w l + h' w' l' - intersection. A box with any size h, w or l <= 0 (KITTI DontCare rows:
-1 sizes, -1000 location) overlaps nothing: IoU 0, for BEV too.

2D boxes [x1, y1, x2, y2]: areas without the +1 of old devkits, 0 when the intersection width
or height is <= 0.

All kernels are numba (cache=True, fastmath off), parallel over pairs in chunks of CHUNK pairs.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import GeometryError

# Corner indices of the 6 faces, pytorch3d order: the two W faces, the two H faces, the two L faces.
FACES = np.array(
    [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [3, 2, 6, 7], [0, 3, 7, 4], [1, 2, 6, 5]],
    dtype=np.int64,
)  # (6, 4)

PLANAR_RTOL = 1e-4  # face corners may leave the face plane by this x the box diagonal
COPLANAR_RTOL = 1e-7  # a vertex this close (x the box diagonal) to a plane is on it
NOISE_FACTOR = 4.0  # tolerances add this x (planarity deviation + input rounding)
AREA_RTOL = 1e-10  # a face with area <= this x diagonal^2 is degenerate
CHUNK = 256  # pairs per parallel work item (scratch buffers are allocated per chunk)
MAX_FACES = 32  # face slots of a clipped polyhedron: 6 + 6 caps, more only when degenerate
MAX_VERTS = 32  # vertices of one face loop (at most 11 without degenerate repeats)
MAX_SEGS = 32  # cut segments of one clip (one per cut face without degenerate repeats)

# Per-face record of a 3D box: nx, ny, nz, d, tolerance (box-wide), reversed winding (0/1).
_NX, _NY, _NZ, _D, _TOL, _FLIP = 0, 1, 2, 3, 4, 5
# Per-box record of a 3D box: centroid x, y, z, bounding radius, volume.
_CX, _CY, _CZ, _RAD, _VOL = 0, 1, 2, 3, 4

# Error codes of the per-box precomputation.
_OK, _NOT_PLANAR, _ZERO_AREA, _ZERO_VOLUME, _NOT_FINITE = 0, 1, 2, 3, 4


# --------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------


def _as_rows(x: np.ndarray, name: str, tail: tuple[int, ...], what: str, finite: bool = True) -> np.ndarray:
    """float64 C-contiguous array of shape (N, *tail); ValueError on other shapes or (when
    `finite`) NaN/inf. An empty input of any shape (e.g. `[]`) is read as zero boxes.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0,) + tail, dtype=np.float64)
    if arr.ndim != len(tail) + 1 or arr.shape[1:] != tail:
        want = ", ".join(["N"] + [str(t) for t in tail])
        raise GeometryError(f"{name} must be {what} of shape ({want}), got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise GeometryError(f"{name}: box {bad} has NaN/inf values")
    return np.ascontiguousarray(arr)


def _as_corners(x: np.ndarray, name: str) -> np.ndarray:
    """Corners (N, 8, 3); NaN/inf are caught per box by _prepare_box, without temporaries."""
    return _as_rows(x, name, (8, 3), "box corners", finite=False)  # (N, 8, 3)


def _as_kitti(x: np.ndarray, name: str) -> np.ndarray:
    return _as_rows(x, name, (7,), "KITTI boxes [x, y, z, h, w, l, ry]")  # (N, 7)


def _as_xyxy(x: np.ndarray, name: str) -> np.ndarray:
    return _as_rows(x, name, (4,), "2D boxes [x1, y1, x2, y2]")  # (N, 4)


def _input_precision(x: np.ndarray) -> float:
    """Machine epsilon of the caller's dtype: float32 corners are only planar to ~1e-7 x |x|."""
    dtype = getattr(x, "dtype", np.dtype(np.float64))
    eps64 = float(np.finfo(np.float64).eps)
    return max(float(np.finfo(dtype).eps), eps64) if np.issubdtype(dtype, np.floating) else eps64


# --------------------------------------------------------------------------------------------
# 3D boxes: per-box precomputation
# --------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False, error_model="numpy")
def _fan_volume(loop, n, rx, ry, rz):
    """6 x the signed volume of the cone from r over the fan triangles of loop[:n] (n, 3)."""
    ax, ay, az = loop[0, 0] - rx, loop[0, 1] - ry, loop[0, 2] - rz
    total = 0.0
    for i in range(1, n - 1):
        bx, by, bz = loop[i, 0] - rx, loop[i, 1] - ry, loop[i, 2] - rz
        cx, cy, cz = loop[i + 1, 0] - rx, loop[i + 1, 1] - ry, loop[i + 1, 2] - rz
        total += ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
    return total


@njit(cache=True, fastmath=False, error_model="numpy")
def _load_face(corner, face, f, loop):
    """loop (4, 3) = corners of face f, wound counter-clockwise about the outward normal."""
    for k in range(4):
        src = FACES[f, 3 - k] if face[_FLIP] else FACES[f, k]
        loop[k, 0], loop[k, 1], loop[k, 2] = corner[src, 0], corner[src, 1], corner[src, 2]


@njit(cache=True, fastmath=False, error_model="numpy")
def _fill_face(corner, f, cx, cy, cz, diag, noise, out):
    """Plane, winding and planarity deviation (in the tolerance slot) of face f of one box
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
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if not length > 2.0 * AREA_RTOL * diag * diag:
        return _ZERO_AREA
    flip = nx * (fx - cx) + ny * (fy - cy) + nz * (fz - cz) < 0.0
    if flip:
        length = -length  # orient away from the centroid
    nx, ny, nz = nx / length, ny / length, nz / length
    d = nx * fx + ny * fy + nz * fz
    dev = 0.0
    for k in range(4):
        p = corner[FACES[f, k]]
        dev = max(dev, abs(nx * p[0] + ny * p[1] + nz * p[2] - d))
    if dev > PLANAR_RTOL * diag + NOISE_FACTOR * noise:
        return _NOT_PLANAR
    out[_NX], out[_NY], out[_NZ], out[_D] = nx, ny, nz, d
    out[_TOL], out[_FLIP] = dev, 1.0 if flip else 0.0
    return _OK


@njit(cache=True, fastmath=False, error_model="numpy")
def _box_volume(c, faces, cx, cy, cz, loop):
    """Volume of box c (8, 3) from its outward-wound faces; the same arithmetic as the volume
    of an unclipped polyhedron, so a box intersected with itself gives IoU 1 bit for bit."""
    total = 0.0
    for f in range(6):
        _load_face(c, faces[f], f, loop)
        total += _fan_volume(loop, 4, cx, cy, cz)
    return total / 6.0


@njit(cache=True, fastmath=False, error_model="numpy")
def _prepare_box(c, eps, faces, meta, status, loop):
    """Faces (6, 6), meta (5,) and status (2,) = (error code, face) of one box c (8, 3) given
    in a dtype of machine epsilon eps (its rounding is eps x the largest |coordinate|)."""
    status[0], status[1] = _OK, -1
    big = 0.0
    for k in range(8):
        for a in range(3):
            if not np.isfinite(c[k, a]):
                status[0] = _NOT_FINITE
                return
            big = max(big, abs(c[k, a]))
    noise = eps * big
    cx, cy, cz = c[:, 0].mean(), c[:, 1].mean(), c[:, 2].mean()
    rad = 0.0
    for k in range(8):
        rad = max(rad, np.sqrt((c[k, 0] - cx) ** 2 + (c[k, 1] - cy) ** 2 + (c[k, 2] - cz) ** 2))
    meta[_CX], meta[_CY], meta[_CZ], meta[_RAD], meta[_VOL] = cx, cy, cz, rad, 0.0
    dev = 0.0
    for f in range(6):
        code = _fill_face(c, f, cx, cy, cz, 2.0 * rad, noise, faces[f])
        if code != _OK:
            status[0], status[1] = code, f
            return
        dev = max(dev, faces[f, _TOL])
    faces[:, _TOL] = COPLANAR_RTOL * 2.0 * rad + NOISE_FACTOR * (dev + noise)
    vol = _box_volume(c, faces, cx, cy, cz, loop)
    if not vol > AREA_RTOL * (2.0 * rad) ** 3:
        status[0] = _ZERO_VOLUME
    meta[_VOL] = vol


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _prepare_boxes(corners, eps, faces, meta, status):
    """Fill faces (N, 6, 6), meta (N, 5) and status (N, 2) for corners (N, 8, 3), in parallel."""
    n = corners.shape[0]
    for c in prange((n + CHUNK - 1) // CHUNK):
        loop = np.empty((4, 3))
        for i in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            _prepare_box(corners[i], eps, faces[i], meta[i], status[i], loop)


def _prepare_unchecked(x: np.ndarray, name: str) -> tuple[np.ndarray, ...]:
    """Corners (N, 8, 3), faces (N, 6, 6), meta (N, 5) and status (N, 2) = (error code, face);
    raises only for a bad shape."""
    corners = _as_corners(x, name)  # (N, 8, 3)
    n = corners.shape[0]
    faces = np.zeros((n, 6, 6))  # (N, 6, 6)
    meta = np.zeros((n, 5))  # (N, 5)
    status = np.zeros((n, 2), dtype=np.int64)  # (N, 2)
    if n:
        _prepare_boxes(corners, _input_precision(x), faces, meta, status)
    return corners, faces, meta, status


def _prepare(x: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated corners (N, 8, 3) with per-box faces (N, 6, 6) and meta (N, 5).

    Raises ValueError (GeometryError) naming the box and face for bad shapes, NaN/inf,
    non-planar faces and degenerate boxes."""
    corners, faces, meta, status = _prepare_unchecked(x, name)
    bad = np.flatnonzero(status[:, 0] != _OK)
    if bad.size:
        i = int(bad[0])
        code, f = int(status[i, 0]), int(status[i, 1])
        reason = {
            _NOT_PLANAR: f"face {f} is not planar (tolerance {PLANAR_RTOL:g} x box diagonal)",
            _ZERO_AREA: f"face {f} has zero area (degenerate box)",
            _ZERO_VOLUME: "has zero volume (degenerate box)",
            _NOT_FINITE: "has NaN/inf values",
        }[code]
        raise GeometryError(f"{name}: box {i}: {reason}")
    return corners, faces, meta


# --------------------------------------------------------------------------------------------
# 3D boxes: clipping a convex polyhedron by a plane
# --------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False, error_model="numpy")
def _plane_sides(verts, nv, nf, plane, sd, side):
    """sd[f, k] = signed distance of vertex k of face f to plane (> 0 outside); side[f] =
    -1 (face inside), 1 (outside), 0 (cut). Returns (min, max) over all live vertices."""
    nx, ny, nz, d = plane[_NX], plane[_NY], plane[_NZ], plane[_D]
    lo, hi = np.inf, -np.inf
    for f in range(nf):
        flo, fhi = np.inf, -np.inf
        for k in range(nv[f]):
            s = nx * verts[f, k, 0] + ny * verts[f, k, 1] + nz * verts[f, k, 2] - d
            sd[f, k] = s
            flo, fhi = min(flo, s), max(fhi, s)
        side[f] = -1 if fhi <= 0.0 else (1 if flo > 0.0 else 0)
        lo, hi = min(lo, flo), max(hi, fhi)
    return lo, hi


@njit(cache=True, fastmath=False, error_model="numpy")
def _crossing(src, i, si, j, sj, dst, m):
    """dst[m] = the point of edge (i, j) on the plane, always interpolated from the inside end,
    so the two faces sharing the edge compute the same bits."""
    if si > 0.0:
        i, j, si, sj = j, i, sj, si
    t = si / (si - sj)
    for a in range(3):
        dst[m, a] = src[i, a] + t * (src[j, a] - src[i, a])


@njit(cache=True, fastmath=False, error_model="numpy")
def _clip_loop(src, n, sd, dst, seg_e, seg_x, n_seg):
    """Sutherland-Hodgman: dst[:m] = loop src[:n] n {s <= 0}, walked from an inside vertex.

    Each new edge of the loop runs from an exit point x (loop leaves the half-space) to the next
    entry point e; the pair is appended to seg_x / seg_e for the cap. Returns (m, n_seg)."""
    start = 0
    while sd[start] > 0.0:  # the caller guarantees an inside vertex
        start += 1
    m = 0
    for step in range(n):
        i = start + step if start + step < n else start + step - n
        j = i + 1 if i + 1 < n else 0
        si, sj = sd[i], sd[j]
        if si <= 0.0 and m < MAX_VERTS:
            dst[m, 0], dst[m, 1], dst[m, 2] = src[i, 0], src[i, 1], src[i, 2]
            m += 1
        if (si <= 0.0) != (sj <= 0.0) and m < MAX_VERTS and n_seg < MAX_SEGS:
            _crossing(src, i, si, j, sj, dst, m)
            target = seg_x if si <= 0.0 else seg_e
            target[n_seg, 0], target[n_seg, 1], target[n_seg, 2] = dst[m, 0], dst[m, 1], dst[m, 2]
            n_seg += 0 if si <= 0.0 else 1  # a segment is complete at its entry point
            m += 1
    return m, n_seg


@njit(cache=True, fastmath=False, error_model="numpy")
def _same_point(a, i, b, j):
    return a[i, 0] == b[j, 0] and a[i, 1] == b[j, 1] and a[i, 2] == b[j, 2]


@njit(cache=True, fastmath=False, error_model="numpy")
def _chain_cap(seg_e, seg_x, n_seg, used, first, loop):
    """One cap loop: from segment `first`, walk e -> x and on to the segment whose entry is this
    exit (the same bits, see _crossing). The cap runs each cut edge opposite to the face that
    owns it, so the polyhedron stays closed and outward-wound. Returns the loop size."""
    n, s = 0, first
    while True:
        used[s] = True
        if n < MAX_VERTS:
            loop[n, 0], loop[n, 1], loop[n, 2] = seg_e[s, 0], seg_e[s, 1], seg_e[s, 2]
            n += 1
        nxt = -1
        for t in range(n_seg):
            if not used[t] and _same_point(seg_x, s, seg_e, t):
                nxt = t
                break
        if nxt < 0:
            return n  # closed (back at `first`), or open only in degenerate cases
        s = nxt


@njit(cache=True, fastmath=False, error_model="numpy")
def _clip_polyhedron(verts, nv, nf, sd, side, buf):
    """Clip the polyhedron (face loops verts (F, V, 3), nv (F,) with 0 for a removed face) in
    place by the plane of the last _plane_sides call; cap loops go to free or new slots.
    Returns the new slot count, 0 if fewer than 4 faces are left."""
    tmp, seg_e, seg_x, used = buf[4], buf[5], buf[6], buf[7]
    n_seg, alive = 0, 0
    for f in range(nf):
        if nv[f] == 0 or side[f] < 0:
            alive += nv[f] > 0
            continue
        if side[f] > 0:
            nv[f] = 0
            continue
        m, n_seg = _clip_loop(verts[f], nv[f], sd[f], tmp, seg_e, seg_x, n_seg)
        for k in range(m):  # explicit loop: a slice assignment would check overlap and copy
            verts[f, k, 0], verts[f, k, 1], verts[f, k, 2] = tmp[k, 0], tmp[k, 1], tmp[k, 2]
        nv[f] = m if m >= 3 else 0
        alive += m >= 3
    used[:n_seg] = False
    slot = 0
    for first in range(n_seg):
        while slot < MAX_FACES and slot < nf and nv[slot] > 0:
            slot += 1  # reuse the slot of a removed face
        if used[first] or slot >= MAX_FACES:
            continue
        n = _chain_cap(seg_e, seg_x, n_seg, used, first, verts[slot])
        if n >= 3:
            nv[slot] = n
            nf = max(nf, slot + 1)
            alive += 1
    return nf if alive >= 4 else 0


# --------------------------------------------------------------------------------------------
# 3D boxes: per-pair kernel
# --------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False, error_model="numpy")
def _corner_sides(corner, faces, tol):
    """For the 8 corners of one box against the 6 planes of the other: (separated: all corners
    outside one plane, inside: all corners inside all planes up to tol, bitmask of the planes
    some corner is outside of by more than tol)."""
    cuts, inside, separated = 0, True, False
    for p in range(6):
        nx, ny, nz, d = faces[p, _NX], faces[p, _NY], faces[p, _NZ], faces[p, _D]
        lo, hi = np.inf, -np.inf
        for k in range(8):
            s = nx * corner[k, 0] + ny * corner[k, 1] + nz * corner[k, 2] - d
            lo, hi = min(lo, s), max(hi, s)
        if lo > 0.0:
            separated = True
        if hi > tol:
            inside = False
            cuts |= 1 << p
    return separated, inside, cuts


@njit(cache=True, fastmath=False, error_model="numpy")
def _load_polyhedron(corner, faces, verts, nv):
    """verts[:6] (F, V, 3) = the outward-wound face loops of a box; returns 6."""
    for f in range(6):
        _load_face(corner, faces[f], f, verts[f])
        nv[f] = 4
    return 6


@njit(cache=True, fastmath=False, error_model="numpy")
def _polyhedron_volume(verts, nv, nf, rx, ry, rz):
    """Volume of a closed polyhedron with outward-wound face loops (divergence theorem)."""
    total = 0.0
    for f in range(nf):
        if nv[f] >= 3:
            total += _fan_volume(verts[f], nv[f], rx, ry, rz)
    return total / 6.0


@njit(cache=True, fastmath=False, error_model="numpy")
def _clipped_volume(ca, fa, ma, fb, cuts, tol, buf):
    """Volume of box A (corners (8, 3), faces (6, 6), meta (5,)) clipped by the planes of B
    in the bitmask cuts; buf = the scratch buffers of _scratch."""
    verts, nv, sd, side = buf[0], buf[1], buf[2], buf[3]
    nf = _load_polyhedron(ca, fa, verts, nv)
    for p in range(6):
        if not cuts & (1 << p):
            continue
        lo, hi = _plane_sides(verts, nv, nf, fb[p], sd, side)
        if hi <= tol:
            continue  # inside up to tol: a shared (coplanar) face is counted once, as A's
        if lo >= -tol:
            return 0.0  # outside up to tol: touching from the other side
        nf = _clip_polyhedron(verts, nv, nf, sd, side, buf)
        if nf == 0:
            return 0.0
    return _polyhedron_volume(verts, nv, nf, ma[_CX], ma[_CY], ma[_CZ])


@njit(cache=True, fastmath=False, error_model="numpy")
def _pair_volume(ca, fa, ma, cb, fb, mb, buf):
    """Exact intersection volume of boxes A and B (corners (8, 3), faces (6, 6), meta (5,))."""
    dx, dy, dz = ma[_CX] - mb[_CX], ma[_CY] - mb[_CY], ma[_CZ] - mb[_CZ]
    reach = ma[_RAD] + mb[_RAD]
    if dx * dx + dy * dy + dz * dz >= reach * reach:
        return 0.0
    tol = fa[0, _TOL] + fb[0, _TOL]
    sep_a, a_in_b, cuts = _corner_sides(ca, fb, tol)
    if sep_a:
        return 0.0
    sep_b, b_in_a, _ = _corner_sides(cb, fa, tol)
    if sep_b:
        return 0.0
    vol = min(ma[_VOL], mb[_VOL])  # nested (identical boxes included): the smaller volume
    if not (a_in_b or b_in_a):
        vol = min(vol, _clipped_volume(ca, fa, ma, fb, cuts, tol, buf))
    return max(0.0, vol)


@njit(cache=True, fastmath=False, error_model="numpy")
def _scratch():
    """Per-thread buffers: polyhedron loops (F, V, 3), loop sizes (F,), vertex distances (F, V),
    face sides (F,), one clipped loop (V, 3), cut segments' entry and exit points (S, 3) and
    their used flags (S,)."""
    return (
        np.empty((MAX_FACES, MAX_VERTS, 3)),
        np.zeros(MAX_FACES, dtype=np.int64),
        np.empty((MAX_FACES, MAX_VERTS)),
        np.empty(MAX_FACES, dtype=np.int64),
        np.empty((MAX_VERTS, 3)),
        np.empty((MAX_SEGS, 3)),
        np.empty((MAX_SEGS, 3)),
        np.empty(MAX_SEGS, dtype=np.bool_),
    )


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _volume_kernel(ca, fa, ma, cb, fb, mb, paired, out):
    """out[k] = intersection volume of pair k: (k // M, k % M), or (k, k) when paired."""
    n_pairs = out.shape[0]
    m = cb.shape[0]
    n_chunks = (n_pairs + CHUNK - 1) // CHUNK
    for c in prange(n_chunks):
        buf = _scratch()
        for k in range(c * CHUNK, min(n_pairs, (c + 1) * CHUNK)):
            i = k if paired else k // m
            j = k if paired else k - i * m
            out[k] = _pair_volume(ca[i], fa[i], ma[i], cb[j], fb[j], mb[j], buf)


# --------------------------------------------------------------------------------------------
# 3D boxes: public API
# --------------------------------------------------------------------------------------------


def box3d_valid(corners: np.ndarray) -> np.ndarray:
    """(N,) True for the boxes (N, 8, 3) that box3d_iou accepts: finite, planar faces (within
    PLANAR_RTOL x diagonal), non-zero face areas and volume. Raises only for a bad shape."""
    return _prepare_unchecked(corners, "corners")[3][:, 0] == _OK


def box3d_volume(corners: np.ndarray) -> np.ndarray:
    """Volumes (N,) of boxes given by corners (N, 8, 3), by the divergence theorem over the faces
    (exact for any convex hexahedron with planar faces, e.g. frustums)."""
    return _prepare(corners, "corners")[2][:, _VOL].copy()


def _overlap(a: np.ndarray, b: np.ndarray, paired: bool) -> tuple[np.ndarray, np.ndarray]:
    """(intersection volumes, IoUs): (N, M), or (N,) for the pairs (a[i], b[i]) when paired."""
    a, fa, ma = _prepare(a, "boxes a")  # (N, 8, 3), (N, 6, 6), (N, 5)
    b, fb, mb = _prepare(b, "boxes b")  # (M, 8, 3), (M, 6, 6), (M, 5)
    if paired and a.shape[0] != b.shape[0]:
        raise GeometryError(f"paired IoU needs len(a) == len(b), got {a.shape[0]} and {b.shape[0]}")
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
    meta = np.stack([x, z, 0.5 * np.hypot(l, w), valid.astype(np.float64), y, h, l * w, h * w * l], axis=-1)  # (N, 8)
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
    for i in range(1, n - 1):  # shoelace over the fan from q[0]
        ax, az = q[i, 0] - q[0, 0], q[i, 1] - q[0, 1]
        bx, bz = q[i + 1, 0] - q[0, 0], q[i + 1, 1] - q[0, 1]
        area += ax * bz - bx * az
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
        raise GeometryError(f"paired IoU needs len(a) == len(b), got {a.shape[0]} and {b.shape[0]}")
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

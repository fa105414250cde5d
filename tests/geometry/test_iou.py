"""Tests of refineany3d.geometry.iou against closed forms, published fixtures and scipy.

The independent reference for rotated boxes builds the 12 half-spaces from (centre, dims, R)
directly (never from corners), intersects them with scipy's HalfspaceIntersection (interior
point from a linprog that maximises the slack; no interior point = empty intersection) and
takes the ConvexHull volume.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

from refineany3d.geometry.iou import (
    box3d_intersection_volume,
    box3d_iou,
    box3d_iou_paired,
    box3d_overlap,
    box3d_overlap_paired,
    box3d_valid,
    box3d_volume,
    iou_2d,
    kitti_3d_iou,
    kitti_3d_iou_paired,
    kitti_bev_iou,
    kitti_bev_iou_paired,
)

# Local corner signs in units of (L/2, H/2, W/2), Omni3D / pytorch3d order.
SIGNS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)  # (8, 3)

UNIT_BOX = (SIGNS + 1.0) / 2.0  # (8, 3): pytorch3d's [0,0,0],[1,0,0],[1,1,0],... unit cube

# pytorch3d tests/test_iou_box3d.py fixtures (numbers only) with their Meshlab volumes.
P3D_BOX1R = np.array(
    [
        [3.1673, -2.2574, 0.4817],
        [4.6470, 0.2223, 2.4197],
        [5.2200, 1.1844, 0.7510],
        [3.7403, -1.2953, -1.1869],
        [-4.9316, 2.5724, 0.4856],
        [-3.4519, 5.0521, 2.4235],
        [-2.8789, 6.0142, 0.7549],
        [-4.3586, 3.5345, -1.1831],
    ]
)
P3D_BOX2R = np.array(
    [
        [0.5623, 4.0647, 3.4334],
        [3.3584, 4.3191, 1.1791],
        [3.0724, -5.9235, -0.3315],
        [0.2763, -6.1779, 1.9229],
        [-2.0773, 4.6121, 0.2213],
        [0.7188, 4.8665, -2.0331],
        [0.4328, -5.3761, -3.5436],
        [-2.3633, -5.6305, -1.2893],
    ]
)
P3D_SKEW_1 = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [-2, -2, 2], [2, -2, 2], [2, 2, 2], [-2, 2, 2]],
    dtype=np.float64,
)
P3D_SKEW_2 = np.array(
    [
        [2.015995, 0.695233, 2.152806],
        [2.832533, 0.663448, 1.576389],
        [2.675445, -0.309592, 1.407520],
        [1.858907, -0.277806, 1.983936],
        [-0.413922, 3.161758, 2.044343],
        [2.852230, 3.034615, -0.261321],
        [2.223878, -0.857545, -0.936800],
        [-1.042273, -0.730402, 1.368864],
    ]
)
P3D_BOX18A = np.array(
    [
        [-105.6248, -32.7026, -1.2279],
        [-106.4690, -30.8895, -1.2279],
        [-106.4690, -30.8895, -3.0279],
        [-105.6248, -32.7026, -3.0279],
        [-110.1575, -34.8132, -1.2279],
        [-111.0017, -33.0001, -1.2279],
        [-111.0017, -33.0001, -3.0279],
        [-110.1575, -34.8132, -3.0279],
    ]
)
P3D_BOX18B = np.array(
    [
        [-105.5094, -32.9504, -1.0641],
        [-106.4272, -30.9793, -1.0641],
        [-106.4272, -30.9793, -3.1916],
        [-105.5094, -32.9504, -3.1916],
        [-110.0421, -35.0609, -1.0641],
        [-110.9599, -33.0899, -1.0641],
        [-110.9599, -33.0899, -3.1916],
        [-110.0421, -35.0609, -3.1916],
    ]
)
# Meshlab works on the 4-decimal corners, whose faces are planar only to ~1e-5 of the box
# size; exact values on such input differ from Meshlab's triangulated hull by up to ~2e-5.
MESHLAB_RTOL = 1e-4


# --------------------------------------------------------------------------------------------
# Helpers: boxes from parameters, and the scipy reference
# --------------------------------------------------------------------------------------------


def corners_of(center: np.ndarray, dims_lhw: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Corners (8, 3) of a box with centre (3,), dims (L, H, W) (3,) and rotation R (3, 3)."""
    return (SIGNS * np.asarray(dims_lhw) / 2.0) @ np.asarray(R).T + np.asarray(center)


def halfspaces_of(center: np.ndarray, dims_lhw: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The 6 half-spaces (6, 4) [n, -b] with n.x <= b, from the box parameters (not corners)."""
    rows = []
    for k in range(3):
        for sign in (1.0, -1.0):
            n = sign * R[:, k]
            rows.append(np.append(n, -(n @ center + dims_lhw[k] / 2.0)))
    return np.array(rows)


def scipy_intersection_volume(box_a: tuple, box_b: tuple) -> float:
    """Reference V of two parametric boxes (centre, dims, R): HalfspaceIntersection + hull."""
    hs = np.vstack([halfspaces_of(*box_a), halfspaces_of(*box_b)])  # (12, 4)
    normals, offsets = hs[:, :3], -hs[:, 3]
    # max t s.t. n_i.x + t <= b_i: t > 0 iff the intersection has an interior.
    res = linprog(
        c=[0, 0, 0, -1],
        A_ub=np.hstack([normals, np.ones((12, 1))]),
        b_ub=offsets,
        bounds=[(None, None)] * 3 + [(None, 1e3)],
        method="highs",
    )
    scale = max(np.max(box_a[1]), np.max(box_b[1]))
    if res.status != 0 or res.x[3] <= 1e-9 * scale:
        return 0.0
    inter = HalfspaceIntersection(hs, res.x[:3])
    return float(ConvexHull(inter.intersections).volume)


def random_box(rng: np.random.Generator, center_scale: float = 20.0) -> tuple:
    """(centre, dims (L, H, W), R) with a full SO(3) rotation and elongated dims."""
    center = rng.uniform(-center_scale, center_scale, 3)
    dims = rng.uniform(0.2, 5.0, 3)
    R = Rotation.random(random_state=rng).as_matrix()
    return center, dims, R


def kitti_corners(row: np.ndarray) -> np.ndarray:
    """Omni3D corners (8, 3) of a KITTI row [x, y, z, h, w, l, ry] (centre = bottom - h/2)."""
    x, y, z, h, w, l, ry = row
    c, s = np.cos(ry), np.sin(ry)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return corners_of(np.array([x, y - h / 2.0, z]), np.array([l, h, w]), R)


# --------------------------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------------------------


def test_identical_boxes_iou_is_one() -> None:
    rng = np.random.default_rng(1)
    boxes = np.stack([UNIT_BOX] + [corners_of(*random_box(rng)) for _ in range(20)])  # (21, 8, 3)
    vol, iou = box3d_overlap_paired(boxes, boxes)
    np.testing.assert_allclose(iou, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vol, box3d_volume(boxes), rtol=1e-12)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("d", [0.1, 0.25, 0.5, 0.9, 0.999])
def test_shift_along_one_axis(axis: int, d: float) -> None:
    """T2: unit cube vs the same shifted by d: V = 1 - d, IoU = (1 - d) / (1 + d)."""
    shifted = UNIT_BOX + d * np.eye(3)[axis]
    vol, iou = box3d_overlap(UNIT_BOX[None], shifted[None])
    assert vol.shape == iou.shape == (1, 1)
    np.testing.assert_allclose(vol[0, 0], 1.0 - d, rtol=1e-12)
    np.testing.assert_allclose(iou[0, 0], (1.0 - d) / (1.0 + d), rtol=1e-12)
    iou_ba = box3d_iou(shifted[None], UNIT_BOX[None])[0, 0]
    np.testing.assert_allclose(iou_ba, (1 - d) / (1 + d), rtol=1e-12)


def test_shift_half_is_one_third() -> None:
    iou = box3d_iou(UNIT_BOX[None], (UNIT_BOX + [0.0, 0.5, 0.0])[None])[0, 0]
    assert iou == pytest.approx(1 / 3, abs=1e-12)


def test_rotated_shifted_copies_share_faces() -> None:
    """pytorch3d 4th-6th tests: shift by (dx, dy, dz), then rotate and translate both boxes."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        dd = rng.uniform(0.0, 1.0, 3)
        R = Rotation.random(random_state=rng).as_matrix()
        t = rng.uniform(-10, 10, 3)
        a = UNIT_BOX @ R.T + t
        b = (UNIT_BOX + dd) @ R.T + t
        expected = np.prod(1.0 - dd)
        np.testing.assert_allclose(box3d_intersection_volume(a[None], b[None])[0, 0], expected, rtol=1e-9)
        np.testing.assert_allclose(box3d_intersection_volume(b[None], a[None])[0, 0], expected, rtol=1e-9)


def test_touching_and_disjoint_boxes_give_zero() -> None:
    for offset in ([1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 100.0, 0], [1.0, 1.0, 0]):
        vol, iou = box3d_overlap(UNIT_BOX[None], (UNIT_BOX + offset)[None])
        assert vol[0, 0] == pytest.approx(0.0, abs=1e-12)
        assert iou[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_cube_rotated_45_about_y() -> None:
    """T3: 2x2x2 cube vs itself rotated 45 deg about y: IoU = 1/sqrt(2) (3D, KITTI 3D, BEV)."""
    R = Rotation.from_euler("y", 45, degrees=True).as_matrix()
    a = corners_of(np.zeros(3), np.full(3, 2.0), np.eye(3))
    b = corners_of(np.zeros(3), np.full(3, 2.0), R)
    assert box3d_iou(a[None], b[None])[0, 0] == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    ka = np.array([[0.0, 1.0, 0.0, 2.0, 2.0, 2.0, 0.0]])
    kb = np.array([[0.0, 1.0, 0.0, 2.0, 2.0, 2.0, np.pi / 4]])
    assert kitti_3d_iou(ka, kb)[0, 0] == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    assert kitti_bev_iou(ka, kb)[0, 0] == pytest.approx(1 / np.sqrt(2), rel=1e-12)


def test_nested_scaled_copy() -> None:
    """A box inside another: IoU = V_small / V_big."""
    rng = np.random.default_rng(3)
    center, dims, R = random_box(rng)
    for s in (0.3, 0.6, 0.95):
        inner = corners_of(center, dims * s, R)
        outer = corners_of(center, dims, R)
        assert box3d_iou(inner[None], outer[None])[0, 0] == pytest.approx(s**3, rel=1e-12)


def test_mirrored_box_is_the_same_box() -> None:
    """A box given with det R = -1 (corner order mirrored) has the same volume and IoUs."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        box_a, box_b = random_box(rng, 0.5), random_box(rng, 0.5)
        mirror = box_a[2] @ np.diag([1.0, 1.0, -1.0])
        a, a_mirror = corners_of(*box_a), corners_of(box_a[0], box_a[1], mirror)
        b = corners_of(*box_b)
        np.testing.assert_allclose(box3d_volume(a_mirror[None]), np.prod(box_a[1]), rtol=1e-12)
        np.testing.assert_allclose(
            box3d_iou(a_mirror[None], b[None]), box3d_iou(a[None], b[None]), rtol=1e-9, atol=1e-12
        )
        assert box3d_iou(a_mirror[None], a[None])[0, 0] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("cast", [np.float32, lambda x: x.astype(np.float32).astype(np.float64)])
def test_float32_boxes_sharing_faces(cast) -> None:
    """Boxes far from the origin, rounded to float32 (passed as float32, or already cast back
    to float64), shifted by 0.3 L along their own x: the 4 side faces are coplanar only up to
    the rounding. IoU must stay within the rounding's effect of 0.7 / 1.3 (never double-count)."""
    rng = np.random.default_rng(11)
    params = [random_box(rng, 60.0) for _ in range(400)]
    a = cast(np.stack([corners_of(*p) for p in params]))
    b = cast(np.stack([corners_of(c + R[:, 0] * 0.3 * d[0], d, R) for c, d, R in params]))
    np.testing.assert_allclose(box3d_iou_paired(a, b), 0.7 / 1.3, atol=1e-4)
    np.testing.assert_allclose(box3d_iou_paired(b, a), 0.7 / 1.3, atol=1e-4)
    iou_aa = box3d_iou_paired(a, a)
    assert np.all(iou_aa == 1.0)


def test_clipping_stays_closed_when_planes_graze_faces() -> None:
    """White-box: clip float32-rounded boxes by their own 6 planes with the coplanar shortcut
    off (tolerance -1), so every plane grazes a face whose vertices lie on both sides of it.
    The polyhedron must stay closed: volume within the rounding of the box's own volume (a cap
    that does not close it is off by a whole face cone, ~1/6 of the volume)."""
    from refineany3d.geometry import iou as impl

    rng = np.random.default_rng(12)
    a = np.stack([corners_of(*random_box(rng, 60.0)) for _ in range(200)]).astype(np.float32)
    corners, faces, meta = impl._prepare(a, "a")
    buf = impl._scratch()
    vols = np.array([impl._clipped_volume(c, f, m, f, 63, -1.0, buf) for c, f, m in zip(corners, faces, meta)])
    np.testing.assert_allclose(vols, meta[:, 4], rtol=1e-4)


def test_volume_of_rotated_boxes() -> None:
    rng = np.random.default_rng(5)
    params = [random_box(rng) for _ in range(30)]
    corners = np.stack([corners_of(*p) for p in params])  # (30, 8, 3)
    np.testing.assert_allclose(box3d_volume(corners), [np.prod(p[1]) for p in params], rtol=1e-12)


# --------------------------------------------------------------------------------------------
# pytorch3d fixtures (T13)
# --------------------------------------------------------------------------------------------


def test_pytorch3d_rotated_pair_meshlab() -> None:
    vols = box3d_volume(np.stack([P3D_BOX1R, P3D_BOX2R]))
    np.testing.assert_allclose(vols, [65.899010, 156.386719], rtol=MESHLAB_RTOL)
    for a, b in ((P3D_BOX1R, P3D_BOX2R), (P3D_BOX2R, P3D_BOX1R)):
        vol, iou = box3d_overlap(a[None], b[None])
        assert vol[0, 0] == pytest.approx(33.558529, rel=MESHLAB_RTOL)
        assert iou[0, 0] == pytest.approx(0.177815, rel=MESHLAB_RTOL)


def test_pytorch3d_skewed_pair() -> None:
    """Frustum-shaped (skewed but planar) boxes: V1 = 14, V2 = 14.000005, V = 5.431122."""
    vols = box3d_volume(np.stack([P3D_SKEW_1, P3D_SKEW_2]))
    np.testing.assert_allclose(vols, [14.0, 14.000005], rtol=1e-6)
    for a, b in ((P3D_SKEW_1, P3D_SKEW_2), (P3D_SKEW_2, P3D_SKEW_1)):
        vol = box3d_intersection_volume(a[None], b[None])[0, 0]
        assert vol == pytest.approx(5.431122, rel=1e-5)


def test_pytorch3d_gh992_coplanar_after_intersection() -> None:
    """2x2x2 cubes at (0,0,0) and (-1,1,0): V = 2 (a zero-area coplanar face after clipping)."""
    a = corners_of(np.zeros(3), np.full(3, 2.0), np.eye(3))
    b = corners_of(np.array([-1.0, 1.0, 0.0]), np.full(3, 2.0), np.eye(3))
    assert box3d_intersection_volume(a[None], b[None])[0, 0] == pytest.approx(2.0, rel=1e-12)


def test_pytorch3d_gh1287_meshlab() -> None:
    vols = box3d_volume(np.stack([P3D_BOX18A, P3D_BOX18B]))
    np.testing.assert_allclose(vols, [18.000067, 23.128527], rtol=MESHLAB_RTOL)
    vol, iou = box3d_overlap(P3D_BOX18A[None], P3D_BOX18B[None])
    assert vol[0, 0] == pytest.approx(17.108501, rel=MESHLAB_RTOL)
    assert iou[0, 0] == pytest.approx(17.108501 / (18.000067 + 23.128527 - 17.108501), rel=MESHLAB_RTOL)
    assert box3d_iou(P3D_BOX18A[None], P3D_BOX18A[None])[0, 0] == pytest.approx(1.0, abs=1e-12)


# --------------------------------------------------------------------------------------------
# Random rotated pairs vs scipy
# --------------------------------------------------------------------------------------------


def random_pairs(rng: np.random.Generator) -> list[tuple[str, tuple, tuple]]:
    """260 (kind, box_a, box_b): overlapping, near, disjoint, nested and identical pairs."""
    pairs = []
    for _ in range(100):  # partly overlapping: centres within a fraction of the sizes
        a = random_box(rng)
        b = random_box(rng, 0.0)
        pairs.append(("overlap", a, (a[0] + rng.normal(0, 0.8, 3), b[1], b[2])))
    for _ in range(40):  # near: bounding spheres overlap, boxes may or may not
        a, b = random_box(rng), random_box(rng, 0.0)
        reach = 0.5 * (np.linalg.norm(a[1]) + np.linalg.norm(b[1]))
        u = rng.normal(size=3)
        centre = a[0] + u / np.linalg.norm(u) * reach * rng.uniform(0.5, 0.95)
        pairs.append(("near", a, (centre, b[1], b[2])))
    for _ in range(40):  # disjoint: far apart
        a, b = random_box(rng), random_box(rng, 0.0)
        pairs.append(("disjoint", a, (a[0] + np.array([30.0, 0, 0]), b[1], b[2])))
    for _ in range(60):  # nested: scaled copy shifted inside
        a = random_box(rng)
        s = rng.uniform(0.2, 0.9)
        shift_local = rng.uniform(-1, 1, 3) * (1 - s) * a[1] / 2 * 0.99
        pairs.append(("nested", a, (a[0] + a[2] @ shift_local, a[1] * s, a[2])))
    for _ in range(20):
        a = random_box(rng)
        pairs.append(("identical", a, a))
    return pairs


def test_random_pairs_against_scipy() -> None:
    rng = np.random.default_rng(6)
    pairs = random_pairs(rng)
    a = np.stack([corners_of(*p[1]) for p in pairs])  # (260, 8, 3)
    b = np.stack([corners_of(*p[2]) for p in pairs])  # (260, 8, 3)
    vol, iou = box3d_overlap_paired(a, b)
    va = np.array([np.prod(p[1][1]) for p in pairs])
    vb = np.array([np.prod(p[2][1]) for p in pairs])
    ref = np.array(
        [
            0.0 if k == "disjoint" else scipy_intersection_volume(pa, pb) if k != "identical" else v
            for (k, pa, pb), v in zip(pairs, va)
        ]
    )  # (260,)
    ref_iou = ref / (va + vb - ref)
    np.testing.assert_allclose(vol, ref, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(iou, ref_iou, rtol=1e-6, atol=1e-9)
    kinds = np.array([k for k, _, _ in pairs])
    nested = kinds == "nested"
    np.testing.assert_allclose(iou[nested], vb[nested] / va[nested], rtol=1e-9)
    np.testing.assert_allclose(iou[kinds == "identical"], 1.0, atol=1e-12)
    assert np.all(iou[kinds == "disjoint"] == 0.0)
    # the mix really contains partial overlaps and near-but-disjoint pairs
    assert np.sum((iou > 0.01) & (iou < 0.99) & ~nested) > 50
    assert np.sum((ref == 0) & (kinds == "near")) > 0


def test_matrix_matches_paired_and_is_symmetric() -> None:
    rng = np.random.default_rng(7)
    a = np.stack([corners_of(*random_box(rng, 1.5)) for _ in range(20)])  # (20, 8, 3)
    b = np.stack([corners_of(*random_box(rng, 1.5)) for _ in range(30)])  # (30, 8, 3)
    iou_ab = box3d_iou(a, b)
    assert iou_ab.shape == (20, 30)
    assert np.any(iou_ab > 0)
    np.testing.assert_allclose(iou_ab, box3d_iou(b, a).T, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(np.diag(iou_ab[:, :20]), box3d_iou_paired(a, b[:20]), rtol=0, atol=0)


def test_empty_inputs_give_empty_arrays() -> None:
    boxes = UNIT_BOX[None].repeat(3, axis=0)  # (3, 8, 3)
    empty = np.zeros((0, 8, 3))
    assert box3d_iou(empty, boxes).shape == (0, 3)
    assert box3d_iou(boxes, empty).shape == (3, 0)
    assert box3d_iou_paired(empty, empty).shape == (0,)
    assert box3d_volume(empty).shape == (0,)
    k = np.zeros((2, 7)) + [0, 1, 5, 1, 1, 1, 0]
    assert kitti_3d_iou(np.zeros((0, 7)), k).shape == (0, 2)
    assert kitti_bev_iou(k, np.zeros((0, 7))).shape == (2, 0)
    assert iou_2d(np.zeros((0, 4)), np.zeros((5, 4))).shape == (0, 5)


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------


def test_wrong_shape_raises() -> None:
    with pytest.raises(ValueError, match=r"\(N, 8, 3\), got shape \(5, 10, 3\)"):
        box3d_iou(np.zeros((5, 10, 3)), UNIT_BOX[None])
    with pytest.raises(ValueError, match=r"got shape \(8, 3\)"):
        box3d_iou(UNIT_BOX, UNIT_BOX[None])
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        kitti_3d_iou(np.zeros((2, 8)), np.zeros((2, 7)))
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        iou_2d(np.zeros((2, 4)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"len\(a\) == len\(b\)"):
        box3d_iou_paired(UNIT_BOX[None], np.stack([UNIT_BOX, UNIT_BOX]))


def test_nan_and_inf_raise() -> None:
    bad = UNIT_BOX.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        box3d_iou(UNIT_BOX[None], bad[None])
    with pytest.raises(ValueError, match="NaN"):
        box3d_volume((UNIT_BOX + np.inf)[None])
    with pytest.raises(ValueError, match="NaN"):
        kitti_bev_iou(np.array([[0, 0, 0, 1, 1, np.nan, 0]]), np.zeros((1, 7)))
    with pytest.raises(ValueError, match="NaN"):
        iou_2d(np.array([[0, 0, np.inf, 1]]), np.array([[0, 0, 1, 1]]))


def test_non_planar_face_raises() -> None:
    rng = np.random.default_rng(8)
    warped = UNIT_BOX + rng.uniform(0, 1, (8, 3))
    with pytest.raises(ValueError, match=r"box 0: face \d is not planar"):
        box3d_iou(warped[None], UNIT_BOX[None])
    lifted = UNIT_BOX.copy()
    lifted[6, 2] += 0.01  # one corner off the planes of faces 1, 3 and 5
    with pytest.raises(ValueError, match=r"box 1: face 1 is not planar"):
        box3d_iou(UNIT_BOX[None], np.stack([UNIT_BOX, lifted]))


def test_valid_mask_flags_the_boxes_that_raise() -> None:
    warped = UNIT_BOX.copy()
    warped[6, 2] += 0.01
    nan_box = UNIT_BOX.copy()
    nan_box[0, 0] = np.nan
    boxes = np.stack([UNIT_BOX, warped, np.zeros((8, 3)), nan_box, P3D_SKEW_1])
    np.testing.assert_array_equal(box3d_valid(boxes), [True, False, False, False, True])
    assert box3d_valid(np.zeros((0, 8, 3))).shape == (0,)


def test_degenerate_box_raises() -> None:
    with pytest.raises(ValueError, match="zero area"):
        box3d_iou(UNIT_BOX[None], np.zeros((1, 8, 3)))
    flat = UNIT_BOX.copy()
    flat[:, 1] = 0.0  # H = 0
    with pytest.raises(ValueError, match="degenerate"):
        box3d_volume(flat[None])


# --------------------------------------------------------------------------------------------
# KITTI
# --------------------------------------------------------------------------------------------


def random_kitti(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    xyz = rng.uniform(-spread, spread, (n, 3)) + [0.0, 1.5, 20.0]
    hwl = rng.uniform(0.5, 4.0, (n, 3))
    ry = rng.uniform(-np.pi, np.pi, (n, 1))
    return np.hstack([xyz, hwl, ry])  # (n, 7)


def test_kitti_vertical_offset() -> None:
    """T4: identical BEV, h = 1.5, bottoms 0.75 apart: 3D IoU = 0.75 / 2.25 = 1/3, BEV IoU = 1."""
    a = np.array([[2.0, 1.6, 15.0, 1.5, 1.7, 4.2, 0.3]])
    b = a.copy()
    b[0, 1] += 0.75
    assert kitti_3d_iou(a, b)[0, 0] == pytest.approx(1 / 3, rel=1e-12)
    assert kitti_3d_iou(b, a)[0, 0] == pytest.approx(1 / 3, rel=1e-12)
    assert kitti_bev_iou(a, b)[0, 0] == pytest.approx(1.0, rel=1e-12)
    b[0, 1] += 0.75  # now only touching
    assert kitti_3d_iou(a, b)[0, 0] == 0.0


def test_kitti_yaw_axes() -> None:
    """ry = pi/2 turns l onto z: (l=4, w=2, ry=pi/2) has the footprint of (l=2, w=4, ry=0)."""
    a = np.array([[0.0, 0.0, 10.0, 1.0, 2.0, 4.0, np.pi / 2]])
    b = np.array([[0.0, 0.0, 10.0, 1.0, 4.0, 2.0, 0.0]])
    assert kitti_bev_iou(a, b)[0, 0] == pytest.approx(1.0, rel=1e-12)
    c = b.copy()
    c[0, 0] += 1.0  # shifted 1 m along x: footprints x in [-1, 1] vs [0, 2], z in [-2, 2]
    assert kitti_bev_iou(a, c)[0, 0] == pytest.approx(1 / 3, rel=1e-12)


def test_kitti_3d_matches_box3d_on_yaw_only_boxes() -> None:
    rng = np.random.default_rng(9)
    a, b = random_kitti(rng, 25, 2.0), random_kitti(rng, 35, 2.0)
    ca = np.stack([kitti_corners(r) for r in a])  # (25, 8, 3)
    cb = np.stack([kitti_corners(r) for r in b])  # (35, 8, 3)
    ref = box3d_iou(ca, cb)  # (25, 35)
    got = kitti_3d_iou(a, b)
    assert np.sum(ref > 0.05) > 50
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(kitti_3d_iou_paired(a, b[:25]), np.diag(got[:, :25]), rtol=0, atol=0)
    np.testing.assert_allclose(kitti_bev_iou(a, b), kitti_bev_iou(b, a).T, rtol=1e-12, atol=1e-14)


def grid_bev_iou(a: np.ndarray, b: np.ndarray, n: int = 1500) -> float:
    """BEV IoU by sampling an n x n grid of cell centres over both footprints."""

    def inside(row, x, z):
        cx, cz, w, l, ry = row[0], row[2], row[4], row[5], row[6]
        c, s = np.cos(ry), np.sin(ry)
        dx = c * (x - cx) - s * (z - cz)  # inverse of x = cx + c dx + s dz, z = cz - s dx + c dz
        dz = s * (x - cx) + c * (z - cz)
        return (np.abs(dx) <= l / 2) & (np.abs(dz) <= w / 2)

    r = max(np.hypot(a[4], a[5]), np.hypot(b[4], b[5]))
    lo = np.minimum(a[[0, 2]], b[[0, 2]]) - r
    hi = np.maximum(a[[0, 2]], b[[0, 2]]) + r
    xs = lo[0] + (np.arange(n) + 0.5) * (hi[0] - lo[0]) / n
    zs = lo[1] + (np.arange(n) + 0.5) * (hi[1] - lo[1]) / n
    x, z = np.meshgrid(xs, zs)
    in_a, in_b = inside(a, x, z), inside(b, x, z)
    return float(np.sum(in_a & in_b) / np.sum(in_a | in_b))


def test_kitti_bev_against_grid_sampling() -> None:
    """Grid of 1500^2 cells: the IoU estimate is within ~perimeter x cell / area, < 5e-3 here."""
    rng = np.random.default_rng(10)
    boxes = random_kitti(rng, 16, 1.0)
    got = kitti_bev_iou_paired(boxes[:8], boxes[8:])
    ref = np.array([grid_bev_iou(boxes[i], boxes[8 + i]) for i in range(8)])
    assert np.sum(ref > 0.05) >= 4
    np.testing.assert_allclose(got, ref, atol=5e-3)


def test_kitti_dontcare_gives_zero() -> None:
    car = np.array([[1.0, 1.7, 12.0, 1.5, 1.6, 3.9, 0.2]])
    dontcare = np.array([[-1000.0, -1000.0, -1000.0, -1.0, -1.0, -1.0, -10.0]])
    zero_size = np.array([[1.0, 1.7, 12.0, 0.0, 1.6, 3.9, 0.2]])  # same place as car, h = 0
    boxes = np.vstack([car, dontcare, zero_size])
    for fn in (kitti_bev_iou, kitti_3d_iou):
        iou = fn(boxes, boxes)
        assert np.all(np.isfinite(iou))
        np.testing.assert_allclose(iou, np.diag([1.0, 0.0, 0.0]), rtol=0, atol=1e-12)
        assert np.all(iou[1:] == 0.0) and np.all(iou[:, 1:] == 0.0)


# --------------------------------------------------------------------------------------------
# 2D
# --------------------------------------------------------------------------------------------


def test_iou_2d_values() -> None:
    a = np.array([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 2.0, 2.0]])
    b = np.array([[5.0, 5.0, 15.0, 15.0], [10.0, 0.0, 20.0, 10.0], [0.0, 0.0, 10.0, 10.0], [1.0, 1.0, 1.0, 5.0]])
    expected = np.array(
        [
            [25.0 / 175.0, 0.0, 1.0, 0.0],  # overlap; touching edge; identical; zero-width box
            [0.0, 0.0, 4.0 / 100.0, 0.0],
        ]
    )
    np.testing.assert_allclose(iou_2d(a, b), expected, rtol=1e-12, atol=0)
    np.testing.assert_allclose(iou_2d(b, a), expected.T, rtol=1e-12, atol=0)

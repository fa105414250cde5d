"""The rasteriser: z-buffer occlusion, perspective-correct depth, near clipping, and the alone
(coverage) pass agreeing with the main pass pixel for pixel."""

from __future__ import annotations

import numpy as np

from refineany3d.synth import raster


def tri(points, d=8):
    """Triangles (T, 3, d) from camera-frame vertex positions (T, 3, 3); other attributes 0."""
    p = np.asarray(points, dtype=np.float64)
    v = np.zeros(p.shape[:2] + (d,))
    v[:, :, :3] = p
    return v


def draw(verts, H=40, W=50, f=40.0):
    sx, sy, iz = raster.project(verts, f, f, W / 2, H / 2)
    invz, tid = np.zeros((H, W)), np.full((H, W), -1, np.int32)
    bary = np.zeros((H, W, 2), np.float32)
    raster.rasterize(sx, sy, iz, H, W, invz, tid, bary)
    return invz, tid, sx, sy


BIG_NEAR = [[-5, -5, 4.0], [5, -5, 4.0], [0, 5, 4.0]]
BIG_FAR = [[-5, -5, 6.0], [5, -5, 6.0], [0, 5, 6.0]]


def test_nearest_surface_wins_in_either_draw_order():
    for order in ([BIG_NEAR, BIG_FAR], [BIG_FAR, BIG_NEAR]):
        invz, tid, _, _ = draw(tri(order))
        near_id = order.index(BIG_NEAR)
        covered = tid >= 0
        assert covered.sum() > 100
        assert np.all(tid[covered] == near_id)
        np.testing.assert_allclose(1 / invz[covered], 4.0)


def test_depth_is_perspective_correct_on_a_tilted_plane():
    # plane z = 5 + 0.5 y through a big triangle; depth at pixel (j, i) from the ray-plane intersection
    pts = np.array([[-6.0, -4.0, 3.0], [6.0, -4.0, 3.0], [0.0, 4.0, 7.0]])
    H, W, f = 40, 50, 40.0
    invz, tid, _, _ = draw(tri([pts]), H, W, f)
    i, j = np.nonzero(tid == 0)
    ry = (i - H / 2) / f  # ray y per unit z
    z_true = 5.0 / (1.0 - 0.5 * ry)
    np.testing.assert_allclose(1.0 / invz[i, j], z_true, rtol=1e-9)


def test_interpenetrating_triangles_split_the_pixels_by_depth():
    a = [[-5, -5, 4.0], [5, -5, 4.0], [0, 5, 8.0]]  # tilts away downwards
    b = [[-5, -5, 8.0], [5, -5, 8.0], [0, 5, 4.0]]  # tilts towards
    invz, tid, _, _ = draw(tri([a, b]))
    assert {0, 1} <= set(np.unique(tid[tid >= 0]))
    rows_a = np.nonzero((tid == 0).any(1))[0]
    rows_b = np.nonzero((tid == 1).any(1))[0]
    assert rows_a.mean() < rows_b.mean()  # a is nearer at the top, b at the bottom


def test_coverage_pass_matches_main_pass_pixel_for_pixel():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-3, -3, 4], [3, 3, 9], (30, 3, 3))
    verts = tri(pts)
    invz, tid, sx, sy = draw(verts)
    mask = raster.coverage(sx, sy, 0, len(pts), 0.0, 0.0, 1.0, 40, 50)
    assert np.array_equal(mask.astype(bool), tid >= 0)
    sub = raster.coverage(sx, sy, 0, len(pts), 7.0, 5.0, 1.0, 20, 30)  # a window of the same grid
    assert np.array_equal(sub, mask[5:25, 7:37])


def test_clip_near_keeps_only_the_part_in_front():
    v = tri(
        [
            [[0, 0, -1.0], [1, 0, 3.0], [0, 1, 3.0]],
            [[0, 0, -1.0], [1, 0, -2.0], [0, 1, 3.0]],
            [[0, 0, -1.0], [1, 0, -2.0], [0, 1, -3.0]],
        ]
    )
    out, mats, objs = raster.clip_near(v, np.arange(3, dtype=np.int32), np.arange(3, dtype=np.int32), 0.1)
    assert sorted(objs.tolist()) == [0, 0, 1]  # one vertex behind: 2 triangles; two behind: 1; three: none
    assert out[:, :, 2].min() >= 0.1 - 1e-12


def test_object_stats_counts_and_tight_box():
    tid = np.full((6, 8), -1, np.int32)
    tid[1:3, 2:5] = 0
    tid[4, 7] = 1
    count, box = raster.object_stats(tid, np.array([0, 1], np.int32), 3)
    assert count.tolist() == [6, 1, 0]
    assert box.tolist() == [[2, 1, 4, 2], [7, 4, 7, 4], [-1, -1, -1, -1]]

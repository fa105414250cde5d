"""Box3D / Camera conventions: spec vectors T1 and T12, ray moves, validation."""

import math

import numpy as np
import pytest

from refineany3d.errors import GeometryError
from refineany3d.geometry import Box3D, Camera, cuboid_corners, rotation_y, yaw_of

KITTI_K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])


def test_t1_corner_order():
    box = Box3D([0, 0, 10], [2, 1, 4], np.eye(3))
    expected = [
        (-2, -0.5, 9),
        (2, -0.5, 9),
        (2, 0.5, 9),
        (-2, 0.5, 9),
        (-2, -0.5, 11),
        (2, -0.5, 11),
        (2, 0.5, 11),
        (-2, 0.5, 11),
    ]
    np.testing.assert_allclose(box.corners(), expected)


def test_corner_order_matches_pytorch3d_unit_box():
    unit = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    box = Box3D([0.5, 0.5, 0.5], [1, 1, 1], np.eye(3))
    np.testing.assert_allclose(box.corners(), unit)


def test_t12_kitti_pedestrian_corners():
    # Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01
    h, w, l, x, y, z, ry = 1.89, 0.48, 1.20, 1.84, 1.47, 8.41, 0.01
    box = Box3D([x, y - h / 2, z], [w, h, l], rotation_y(ry))
    expected = [
        (1.2376, -0.42, 8.1760),
        (2.4376, -0.42, 8.1640),
        (2.4376, 1.47, 8.1640),
        (1.2376, 1.47, 8.1760),
        (1.2424, -0.42, 8.6560),
        (2.4424, -0.42, 8.6440),
        (2.4424, 1.47, 8.6440),
        (1.2424, 1.47, 8.6560),
    ]
    np.testing.assert_allclose(box.corners(), expected, atol=1e-4)
    assert round(ry - math.atan2(x, z), 4) == -0.2054


def test_batched_corners_equal_single():
    rng = np.random.default_rng(0)
    R = rotation_y(rng.uniform(-3, 3, 5))
    c, d = rng.normal(size=(5, 3)) + [0, 0, 20], rng.uniform(0.5, 4, (5, 3))
    batch = cuboid_corners(c, d, R)  # (5, 8, 3)
    for i in range(5):
        np.testing.assert_allclose(batch[i], Box3D(c[i], d[i], R[i]).corners())


def test_ray_move_keeps_projection_dims_and_rotation():
    cam = Camera(KITTI_K, 1242, 375)
    box = Box3D([3.0, 1.2, 20.0], [1.6, 1.5, 3.9], rotation_y(0.7))
    moved = box.with_depth(27.5)
    assert moved.depth == pytest.approx(27.5)
    np.testing.assert_allclose(cam.project(moved.center), cam.project(box.center), atol=1e-9)
    np.testing.assert_array_equal(moved.dims, box.dims)
    np.testing.assert_array_equal(moved.R, box.R)
    np.testing.assert_allclose(moved.center / moved.depth, box.center / box.depth)
    assert box.shifted_depth(-2.0).depth == pytest.approx(18.0)


def test_s_obj_and_volume():
    box = Box3D([0, 0, 5], [1.0, 2.0, 3.0], np.eye(3))
    assert box.s_obj == pytest.approx(2.0)
    assert box.volume == pytest.approx(6.0)


def test_yaw_roundtrip_and_robust_to_pitch():
    for ry in np.linspace(-3.1, 3.1, 13):
        assert yaw_of(rotation_y(ry)) == pytest.approx(ry)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(center=[0, 0, np.nan], dims=[1, 1, 1], R=np.eye(3)), "NaN"),
        (dict(center=[0, 0, 5], dims=[1, 0, 1], R=np.eye(3)), "positive"),
        (dict(center=[0, 0, 5], dims=[1, -1, 1], R=np.eye(3)), "positive"),
        (dict(center=[0, 0, 5], dims=[1, 1, 1], R=np.diag([1, 1, -1])), "not a rotation"),
        (dict(center=[0, 0, 5], dims=[1, 1, 1], R=np.eye(3) * 2), "not a rotation"),
        (dict(center=[0, 0, 5], dims=[1, 1, np.inf], R=np.eye(3)), "positive"),
    ],
)
def test_box_rejects_bad_values(kwargs, match):
    with pytest.raises(GeometryError, match=match):
        Box3D(kwargs["center"], kwargs["dims"], kwargs["R"])


@pytest.mark.parametrize(
    "K, w, h, match",
    [
        (np.diag([0.0, 700, 1]), 100, 100, "positive"),
        (np.diag([-5.0, 700, 1]), 100, 100, "positive"),
        (np.array([[700, 0, np.nan], [0, 700, 50], [0, 0, 1]]), 100, 100, "NaN"),
        (np.eye(4), 100, 100, "3x3"),
        (np.diag([700.0, 700, 1]), 0, 100, "image size"),
    ],
)
def test_camera_rejects_bad_intrinsics(K, w, h, match):
    with pytest.raises(GeometryError, match=match):
        Camera(K, w, h)


def test_ray_move_rejects_non_positive_depth():
    box = Box3D([0, 0, 5], [1, 1, 1], np.eye(3))
    with pytest.raises(GeometryError):
        box.with_depth(0.0)
    with pytest.raises(GeometryError):
        Box3D([0, 0, -5], [1, 1, 1], np.eye(3)).with_depth(3.0)


def test_camera_project_backproject_and_scaled():
    cam = Camera(KITTI_K, 1242, 375)
    pts = np.array([[1.0, -0.5, 10.0], [-4.0, 1.5, 30.0]])
    uv = cam.project(pts)
    np.testing.assert_allclose(cam.backproject(uv, pts[:, 2]), pts)
    s = cam.scaled(0.5)
    assert (s.width, s.height) == (621, 188)
    np.testing.assert_allclose(s.project(pts), uv * 0.5)

"""The detector's box parameterisation: exact round trip, allocentric yaw, symmetry mod pi."""

from __future__ import annotations

import numpy as np

from refineany3d.detector.encoding import allocentric_yaw, decode_boxes, encode_targets, fit_priors, rotation_from
from refineany3d.geometry import Box3D, box3d_iou

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def random_boxes(rng, n=20):
    boxes, box2d = [], []
    for _ in range(n):
        c = np.array([rng.uniform(-5, 5), rng.uniform(-1, 2), rng.uniform(4, 40)])
        tilt = rng.normal(0, 0.3, 3)
        down = np.array([0.0, 1.0, 0.0]) + np.array([tilt[0], 0, tilt[2]])
        R = rotation_from(down, rng.uniform(-np.pi, np.pi), c)
        b = Box3D(c, rng.uniform(0.5, 4, 3), R)
        uv = (b.corners() @ K.T)[:, :2] / (b.corners() @ K.T)[:, 2:]
        box2d.append(np.concatenate([uv.min(0), uv.max(0)]) + rng.normal(0, 2, 4))
        boxes.append(b)
    return boxes, np.array(box2d)


def test_encode_decode_round_trip_is_exact():
    rng = np.random.default_rng(0)
    boxes, box2d = random_boxes(rng)
    Ks = np.repeat(K[None], len(boxes), 0)
    prior = np.array([[1.5, 1.5, 3.0]] * len(boxes))
    t = encode_targets(boxes, Ks, box2d, prior)
    out = decode_boxes({k: t[k] for k in ("depth", "dims", "rot", "down", "offset")}, Ks, box2d, prior)
    for a, b in zip(out, boxes):
        np.testing.assert_allclose(a.center, b.center, atol=1e-9)
        np.testing.assert_allclose(a.dims, b.dims, atol=1e-9)
        assert box3d_iou(a.corners()[None], b.corners()[None])[0, 0] > 0.999999  # equal up to a half turn


def test_allocentric_yaw_is_the_same_for_the_same_view_anywhere_on_the_ray():
    down = np.array([0.0, 1.0, 0.0])
    c1, c2 = np.array([2.0, 0.5, 10.0]), np.array([6.0, 1.5, 30.0])
    for alpha in (-1.0, 0.3, 2.0):
        assert np.isclose(allocentric_yaw(rotation_from(down, alpha, c1), c1), alpha)
        assert np.isclose(allocentric_yaw(rotation_from(down, alpha, c2), c2), alpha)


def test_rotation_from_is_a_proper_rotation_with_the_given_down_axis():
    down = np.array([0.1, 0.9, 0.4])
    R = rotation_from(down, 0.7, np.array([1.0, 0.0, 5.0]))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(R[:, 1], down / np.linalg.norm(down))


def test_priors_are_category_medians_with_an_unknown_row():
    pri = fit_priors(["car", "car", "car", "cup"], np.array([[1, 1, 4], [2, 2, 5], [3, 3, 6], [0.1, 0.1, 0.1]], float))
    assert pri.names == ["car", "cup"]
    np.testing.assert_allclose(pri.of(np.array([pri.index("car")]))[0], [2, 2, 5])
    assert pri.index("bicycle") == 2  # the unknown row: the global median
    np.testing.assert_allclose(pri.of(np.array([2]))[0], [1.5, 1.5, 4.5])

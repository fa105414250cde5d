"""Wireframe clipping at the near plane and 2D envelopes."""

import numpy as np
import pytest

from refineany3d.geometry import (
    EDGES,
    NEAR_PLANE,
    Box3D,
    Camera,
    clip_edges_near,
    geometric_truncation,
    projected_envelope,
    truncated_envelope,
    wireframe_segments,
)

CAM = Camera(np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), 640, 480)


def test_box_in_front_keeps_all_12_edges_unchanged():
    box = Box3D([0, 0, 10], [2, 1, 4], np.eye(3))
    seg, ids = clip_edges_near(box.corners())
    assert seg.shape == (12, 2, 3) and list(ids) == list(range(12))
    np.testing.assert_allclose(seg[:, 0], box.corners()[EDGES[:, 0]])


def test_box_straddling_camera_is_clipped_at_near_plane():
    box = Box3D([0, 0, 1.0], [2, 1, 4], np.eye(3))  # z from 0 to 2: the z- face (z=0) is behind near
    seg, ids = clip_edges_near(box.corners())
    assert box.is_behind()
    assert np.all(seg[..., 2] >= NEAR_PLANE - 1e-12)
    assert set(ids.tolist()) == set(range(4, 12))  # the z- face's 4 edges are fully behind
    connectors = seg[np.isin(ids, [8, 9, 10, 11])]
    np.testing.assert_allclose(np.sort(connectors[..., 2], axis=1)[:, 0], NEAR_PLANE)
    uv, _ = wireframe_segments(box, CAM)
    assert np.all(np.isfinite(uv))


def test_box_fully_behind_has_no_segments_or_envelope():
    box = Box3D([0, 0, -5], [1, 1, 1], np.eye(3))
    seg, _ = wireframe_segments(box, CAM)
    assert seg.shape == (0, 2, 2)
    assert projected_envelope(box, CAM) is None and truncated_envelope(box, CAM) is None
    assert geometric_truncation(box, CAM) == 1.0


def test_envelopes_for_centred_box():
    box = Box3D([0, 0, 10], [2, 2, 2], np.eye(3))
    env = projected_envelope(box, CAM)
    # nearest face at z=9 spans +-1 m: 500 * 1 / 9 px around the principal point
    np.testing.assert_allclose(env, [320 - 500 / 9, 240 - 500 / 9, 320 + 500 / 9, 240 + 500 / 9])
    np.testing.assert_allclose(truncated_envelope(box, CAM), env)
    assert geometric_truncation(box, CAM) == pytest.approx(0.0)


def test_truncated_envelope_is_clipped_to_image():
    box = Box3D([6.0, 0, 10], [2, 2, 2], np.eye(3))  # right part leaves the image
    proj, trunc = projected_envelope(box, CAM), truncated_envelope(box, CAM)
    assert proj[2] > CAM.width - 1 and trunc[2] == CAM.width - 1
    assert 0.0 < geometric_truncation(box, CAM) < 1.0

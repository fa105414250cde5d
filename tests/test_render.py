"""The shared render function: crop transform, K mapping, wireframe only differs between samples."""

import numpy as np
import pytest

from refineany3d.errors import GeometryError
from refineany3d.geometry import Box3D, Camera, projected_envelope
from refineany3d.render import (
    HORIZON_RGB,
    WIRE_RGB,
    CropTransform,
    GroundPlane,
    crop_image,
    draw_box2d,
    drop_lines_in_crop,
    horizon_in_crop,
    render_sample,
    wireframe_extent,
    wireframe_in_crop,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def test_crop_is_square_with_margin_and_maps_box_centre_to_crop_centre():
    t = CropTransform.around_box([100, 200, 200, 260])
    assert t.scale == pytest.approx(336 / 150)
    np.testing.assert_allclose(t.to_crop([150, 230]), [168, 168])
    np.testing.assert_allclose(t.to_crop([[100, 230], [200, 230]])[:, 0], [168 - 112, 168 + 112])


def test_crop_camera_equals_image_projection_mapped_into_crop():
    box = Box3D([0.4, 0.3, 9.0], [1.2, 1.0, 2.0], np.eye(3))
    env = projected_envelope(box, Camera(K, 640, 480))
    t = CropTransform.around_box(env)
    cam_c = t.camera(K)
    pts = box.corners()
    np.testing.assert_allclose(cam_c.project(pts), t.to_crop(Camera(K, 640, 480).project(pts)), atol=1e-9)
    w, h = wireframe_extent(t, box, K)
    assert max(w, h) == pytest.approx(336 / 1.5)


def test_crop_pixels_come_from_the_image_and_pad_outside():
    img = np.zeros((480, 640, 3), np.uint8)
    img[230:250, 310:330] = (10, 200, 30)
    crop = crop_image(img, CropTransform.around_box([300, 220, 340, 260]))
    assert crop.shape == (336, 336, 3)
    assert tuple(crop[168, 168]) == (10, 200, 30)
    edge = crop_image(img, CropTransform.around_box([600, 440, 660, 500]))
    assert edge[-1, -1].tolist() == [0, 0, 0]


def test_render_sample_differs_only_by_wireframe_and_leaves_crop_untouched():
    rng = np.random.default_rng(0)
    crop = rng.integers(0, 255, (336, 336, 3), dtype=np.uint8)
    box = Box3D([0.0, 0.0, 10.0], [1.5, 1.5, 3.0], np.eye(3))
    t = CropTransform.around_box(projected_envelope(box, Camera(K, 640, 480)))
    before = crop.copy()
    a, b = render_sample(crop, t, box, K), render_sample(crop, t, box.shifted_depth(3.0), K)
    np.testing.assert_array_equal(crop, before)
    assert (a != crop).any() and (a != b).any()
    changed = (a != crop).any(-1)
    assert np.all(a[changed][:, 1].astype(int) >= crop[changed][:, 1])  # only blended towards green
    far_w, _ = wireframe_extent(t, box.shifted_depth(3.0), K)
    near_w, _ = wireframe_extent(t, box, K)
    assert far_w < near_w  # a too-far box projects too small


def test_partly_behind_box_renders_without_error_and_degenerate_crop_raises():
    crop = np.zeros((336, 336, 3), np.uint8)
    t = CropTransform.around_box([0, 0, 640, 480])
    out = render_sample(crop, t, Box3D([0, 0, 1.0], [2, 1, 4], np.eye(3)), K)
    assert out.any() and np.isfinite(wireframe_in_crop(t, Box3D([0, 0, 1.0], [2, 1, 4], np.eye(3)), K)).all()
    with pytest.raises(GeometryError):
        CropTransform.around_box([10, 10, 10, 10])
    assert draw_box2d(crop, t, [300, 220, 340, 260])[..., 0].any()


# ---------------------------------------------------------------- the ground overlay (issue 12, item 4)

LEVEL = GroundPlane((0.0, 1.0, 0.0), 1.6)  # a level camera 1.6 m over flat ground


def test_the_horizon_of_a_level_camera_is_the_principal_row():
    box = Box3D([0.0, 1.1, 10.0], [1.6, 1.0, 4.0], np.eye(3))  # on the ground (bottom at y = 1.6), below the eye
    t = CropTransform.around_box(projected_envelope(box, Camera(K, 640, 480)))
    (u1, v1), (u2, v2) = horizon_in_crop(t, K, LEVEL)
    row = t.to_crop([0.0, 240.0])[1]
    assert abs(v1 - row) <= 1 and abs(v2 - row) <= 1 and abs(u2 - u1) >= 330  # across the whole crop
    crop = np.zeros((336, 336, 3), np.uint8)
    img = render_sample(crop, t, box, K, ground=LEVEL)
    r = int(round(row))
    band = img[r - 1 : r + 2].astype(int)  # (3, 336, 3): the anti-aliased line's rows
    cyan = (band[..., 1] > 100) & (band[..., 2] > 100) & (band[..., 0] < 60)
    assert cyan.any(0).sum() > 300 and HORIZON_RGB == (0, 255, 255)


def test_drop_lines_are_points_for_a_box_on_the_ground_and_long_for_one_floating():
    on = Box3D([0.0, 0.8, 10.0], [1.6, 1.6, 4.0], np.eye(3))
    t = CropTransform.around_box(projected_envelope(on, Camera(K, 640, 480)))
    seg = drop_lines_in_crop(t, on, K, LEVEL)
    assert seg.shape == (4, 2, 2) and np.abs(seg[:, 0] - seg[:, 1]).max() < 1e-6
    floating = Box3D([0.0, -0.2, 10.0], [1.6, 1.6, 4.0], np.eye(3))  # 1 m above the ground
    seg = drop_lines_in_crop(t, floating, K, LEVEL)
    feet = t.camera(K).project(floating.corners()[floating.corners()[:, 1] > 0.5] + [0.0, 1.0, 0.0])  # (4, 2)
    np.testing.assert_allclose(np.sort(seg[:, 1], axis=0), np.sort(feet, axis=0), atol=1e-6)
    assert (seg[:, 1, 1] > seg[:, 0, 1]).all()  # the feet lie below the corners in the picture


def test_without_a_ground_the_render_is_the_plain_wireframe():
    rng = np.random.default_rng(1)
    crop = rng.integers(0, 255, (336, 336, 3), dtype=np.uint8)
    box = Box3D([0.0, 0.3, 10.0], [1.6, 1.6, 4.0], np.eye(3))
    t = CropTransform.around_box(projected_envelope(box, Camera(K, 640, 480)))
    plain, overlay = render_sample(crop, t, box, K), render_sample(crop, t, box, K, ground=LEVEL)
    np.testing.assert_array_equal(plain, render_sample(crop, t, box, K, ground=None))
    assert (plain != overlay).any()
    wire = (plain == WIRE_RGB).all(-1)  # the wireframe's solid pixels (its anti-aliased rim blends)
    assert wire.sum() > 100 and (overlay[wire] == WIRE_RGB).all()  # drawn on top of the overlay

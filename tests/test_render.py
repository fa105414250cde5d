"""The shared render function: crop transform, K mapping, wireframe only differs between samples."""

import numpy as np
import pytest

from refineany3d.errors import GeometryError
from refineany3d.geometry import Box3D, Camera, projected_envelope
from refineany3d.render import CropTransform, crop_image, draw_box2d, render_sample, wireframe_extent, wireframe_in_crop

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

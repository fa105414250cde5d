"""Wireframes land where the boxes project; partly-behind boxes draw; pictures are written."""

import numpy as np

from refineany3d.geometry import Box3D, Camera, wireframe_segments
from refineany3d.viz import Style, category_color, draw_box, render_image

CAM = Camera(np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), 640, 480)


def test_wireframe_pixels_sit_on_projected_edges():
    img = np.zeros((480, 640, 3), np.uint8)
    box = Box3D([0.5, 0.2, 8.0], [1.5, 1.2, 3.0], np.eye(3))
    assert draw_box(img, box, CAM, Style((0, 255, 0), thickness=1))
    seg, _ = wireframe_segments(box, CAM)
    mid = seg.mean(axis=1)  # (12, 2) midpoints of the projected edges
    for u, v in mid:
        patch = img[int(v) - 1 : int(v) + 2, int(u) - 1 : int(u) + 2, 1]
        assert patch.max() > 0, (u, v)
    lo, hi = seg.reshape(-1, 2).min(0), seg.reshape(-1, 2).max(0)
    ys, xs = np.nonzero(img[..., 1])
    assert xs.min() >= lo[0] - 2 and xs.max() <= hi[0] + 2 and ys.min() >= lo[1] - 2 and ys.max() <= hi[1] + 2


def test_box_partly_behind_camera_draws_and_fully_behind_does_not():
    img = np.zeros((480, 640, 3), np.uint8)
    assert draw_box(img, Box3D([0, 0, 1.0], [2, 1, 4], np.eye(3)), CAM, Style((255, 255, 255)))
    assert img.any()
    blank = np.zeros_like(img)
    assert not draw_box(blank, Box3D([0, 0, -5.0], [1, 1, 1], np.eye(3)), CAM, Style((255, 255, 255)))
    assert not blank.any()


def test_render_image_draws_gt_and_predictions_in_category_colours():
    box = Box3D([0, 0.5, 10], [1.6, 1.5, 3.9], np.eye(3))
    gt = [{"category_name": "car", "valid3D": True, **box.to_json()}]
    pred = [
        {
            "category_name": "car",
            "category_id": 1,
            "score": 0.8,
            "center_cam": [0, 0.5, 12],
            "dimensions": [1.6, 1.5, 3.9],
            "pose": np.eye(3).tolist(),
        }
    ]
    img = np.zeros((480, 640, 3), np.uint8)
    out = render_image(img, CAM, gt, pred, min_score=0.0)
    assert not img.any() and out.any()  # input untouched
    color = np.array(category_color("car"))
    assert np.any(np.all(out == color, axis=-1))
    assert category_color("car") != category_color("pedestrian")
    assert category_color("car") == category_color("car")

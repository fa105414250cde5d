"""The auto-labeler's lift on constructed depth maps whose surface depth is known, the offset
formula, depth-map reading and degradation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from refineany3d.autolabel.depth import degrade_depth, read_depth
from refineany3d.autolabel.lift import fit_down, lift_box, surface_depth, surface_offset
from refineany3d.config import DegradeConfig
from refineany3d.detector.encoding import rotation_from
from refineany3d.errors import DataError
from refineany3d.geometry import Box3D, Camera

CAM = Camera(np.array([[400.0, 0, 159.5], [0, 400.0, 119.5], [0, 0, 1]]), 320, 240)
DOWN = np.array([0.0, 1.0, 0.0])


def rendered_depth(box: Box3D, background: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
    """Exact z-buffer of one box in front of a far wall, by ray casting every pixel (slab test);
    returns the depth map and the box's tight 2D box."""
    v, u = np.mgrid[0 : CAM.height, 0 : CAM.width]
    rays = CAM.backproject(np.stack([u, v], -1).reshape(-1, 2).astype(float), 1.0)  # (P, 3), z = 1
    o = -box.R.T @ box.center  # camera centre in box coordinates
    d = rays @ box.R  # ray directions in box coordinates
    half = np.array([box.dims[2], box.dims[1], box.dims[0]]) / 2  # local x = l, y = h, z = w
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o) / d, (half - o) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_near <= t_far) & (t_near > 0)
    depth = np.where(hit, t_near, background).reshape(CAM.height, CAM.width)  # z = t for z = 1 rays
    ys, xs = np.nonzero(hit.reshape(CAM.height, CAM.width))
    return depth.astype(np.float32), np.array([xs.min(), ys.min(), xs.max(), ys.max()], float)


@pytest.mark.parametrize("alpha", [0.0, 0.6, np.pi / 2])
def test_a_box_of_known_surface_lifts_to_its_centre_depth(alpha):
    center = np.array([0.8, 0.5, 12.0])
    gt = Box3D(center, np.array([1.8, 1.5, 4.2]), rotation_from(DOWN, alpha, center))
    depth, box2d = rendered_depth(gt)
    lifted = lift_box(depth, CAM, box2d, gt.dims, DOWN, 0.5, 50.0, 24, True, False)
    assert lifted is not None
    assert lifted.surface_depth < gt.depth  # the visible surface is in front of the centre
    assert abs(lifted.box.depth - gt.depth) / gt.depth < 0.03
    assert lifted.offset > 0 and lifted.score > 0


def test_a_face_on_box_reads_its_front_face_and_adds_half_its_depth_extent():
    center = np.array([0.0, 0.0, 10.0])
    gt = Box3D(center, np.array([2.0, 1.0, 3.0]), rotation_from(DOWN, 0.0, center))  # local z (w) faces the camera
    depth, box2d = rendered_depth(gt)
    z_s, n, spread = surface_depth(depth, box2d, 0.5, 50.0)
    assert z_s == pytest.approx(10.0 - 1.0, abs=0.02) and n > 100 and spread < 0.01
    assert surface_offset(gt.dims, gt.R, center) == pytest.approx(1.0)  # w / 2 seen face-on
    lifted = lift_box(depth, CAM, box2d, gt.dims, DOWN, 0.5, 50.0, 1, False, False)
    assert lifted.box.depth == pytest.approx(10.0, abs=0.03)


def test_no_valid_depth_in_the_region_gives_no_label():
    depth = np.zeros((CAM.height, CAM.width), np.float32)
    assert lift_box(depth, CAM, np.array([100.0, 100, 140, 140]), np.ones(3), DOWN, 0.5, 30.0, 4, True, False) is None


def test_the_support_plane_normal_is_found_under_a_pitched_camera():
    pitch = np.radians(35)
    down = np.array([0.0, np.cos(pitch), np.sin(pitch)])  # the floor's downward normal seen by the camera
    v, u = np.mgrid[0 : CAM.height, 0 : CAM.width]
    rays = CAM.backproject(np.stack([u, v], -1).reshape(-1, 2).astype(float), 1.0)
    t = 1.5 / np.clip(rays @ down, 1e-3, None)  # the plane down . x = 1.5 (camera 1.5 m above it)
    depth = np.where(rays @ down > 0.05, t, 0.0).reshape(CAM.height, CAM.width).astype(np.float32)
    n = fit_down(depth, CAM, np.random.default_rng(0))
    assert np.degrees(np.arccos(np.clip(n @ down, -1, 1))) < 1.0


def test_degradation_keeps_holes_and_applies_one_global_scale():
    rng = np.random.default_rng(0)
    depth = np.full((60, 80), 10.0, np.float32)
    depth[:, :10] = 0.0
    out, scale = degrade_depth(depth, rng, DegradeConfig(scale_sigma=0.2, far_bias=0.0, noise_rel=0.0, edge_blur_px=1))
    assert np.all(out[:, :10] == 0) and scale != 1.0
    np.testing.assert_allclose(out[:, 10:], 10.0 * scale, rtol=1e-5)
    out2, _ = degrade_depth(
        depth, np.random.default_rng(1), DegradeConfig(noise_rel=0.05, scale_sigma=0.0, far_bias=0.0)
    )
    assert 0.01 < np.std(out2[:, 20:]) / 10.0 < 0.1


def test_read_depth_checks_format_and_size(tmp_path):
    q = np.full((24, 32), 2560, np.uint16)  # 10 m at 256 per metre
    cv2.imwrite(str(tmp_path / "a.png"), q)
    assert read_depth(tmp_path / "a.png", 256.0, (24, 32))[0, 0] == pytest.approx(10.0)
    np.save(tmp_path / "b.npy", np.full((24, 32), np.nan, np.float32))
    assert np.all(read_depth(tmp_path / "b.npy") == 0)  # non-finite -> no depth
    with pytest.raises(DataError, match="is 32x24, its image is 40x30"):
        read_depth(tmp_path / "a.png", 256.0, (30, 40))
    cv2.imwrite(str(tmp_path / "c.png"), np.zeros((24, 32, 3), np.uint8))
    with pytest.raises(DataError, match="single-channel 16-bit"):
        read_depth(tmp_path / "c.png")
    with pytest.raises(DataError, match="not found"):
        read_depth(tmp_path / "missing.png")

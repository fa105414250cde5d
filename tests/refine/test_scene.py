"""refine.scene and refine.fusion on exact synthetic geometry: boxes standing on a known plane."""

from __future__ import annotations

import numpy as np
import pytest

from refineany3d.geometry import Box3D
from refineany3d.geometry.box import rotation_y
from refineany3d.refine.fusion import NEVER, DatasetFusion, FusionModel, target_depths
from refineany3d.refine.scene import (
    GroundPrior,
    angles_of,
    center_ground_depth,
    fit_ground,
    ground_depth,
    ground_hints,
    normal_of,
)

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
SIZE = (640, 480)
PITCH, ROLL, HEIGHT = np.deg2rad(4.0), np.deg2rad(0.5), 1.6


def camera_from_world(pitch: float, roll: float) -> np.ndarray:
    """R (3, 3) with n_cam = R @ (0, 1, 0): the world's down axis seen from the camera."""
    n = normal_of(pitch, roll)
    x = np.cross(n, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    z = np.cross(x, n)
    return np.stack([x, n, z], axis=1)


def box_on_ground(x: float, z: float, dims=(1.8, 1.5, 4.2), yaw: float = 0.3) -> Box3D:
    """A box whose bottom face lies on the plane n . X = HEIGHT, at world (x, z)."""
    Rw = camera_from_world(PITCH, ROLL)
    w, h, l = dims
    center_w = np.array([x, HEIGHT - h / 2, z])  # world frame with y down, camera at the origin
    return Box3D(Rw @ center_w, dims, Rw @ rotation_y(yaw))


def envelope(box: Box3D) -> np.ndarray:
    uvw = box.corners() @ K.T
    uv = uvw[:, :2] / uvw[:, 2:]
    return np.concatenate([uv.min(0), uv.max(0)])


@pytest.fixture()
def street() -> list[Box3D]:
    return [
        box_on_ground(x, z, yaw=0.2 * k) for k, (x, z) in enumerate([(-3, 12), (2.5, 18), (-4, 25), (3, 30), (0.5, 9)])
    ]


def test_normal_and_angles_are_inverse():
    p, r = angles_of(normal_of(0.3, -0.05))
    assert p == pytest.approx(0.3) and r == pytest.approx(-0.05)
    assert np.linalg.norm(normal_of(0.7, 0.1)) == pytest.approx(1.0)


def test_the_plane_is_recovered_from_boxes_on_it(street):
    fit = fit_ground(street, GroundPrior(1.2, 1.0, 0.0, 0.2, 0.1, 0.01), rel_sd=0.002)
    assert fit.height == pytest.approx(HEIGHT, abs=2e-3)
    assert fit.pitch == pytest.approx(PITCH, abs=1e-3) and fit.roll == pytest.approx(ROLL, abs=1e-3)
    assert fit.n_boxes == 5 and fit.chi2_dof < 1.0


def test_both_ground_depths_are_exact_on_the_true_plane(street):
    for b in street:
        assert center_ground_depth(b, PITCH, ROLL, HEIGHT) == pytest.approx(b.depth, rel=1e-6)
        # the envelope's bottom row is the lowest corner's row: the contact-row depth is exact too
        assert ground_depth(b, envelope(b), K, PITCH, ROLL, HEIGHT) == pytest.approx(b.depth, rel=1e-6)
        moved = b.with_depth(b.depth * 1.1)  # a depth error does not change either ground depth
        assert center_ground_depth(moved, PITCH, ROLL, HEIGHT) == pytest.approx(b.depth, rel=1e-6)


def test_hints_are_leave_one_out_and_a_cut_box_has_no_contact_row(street):
    prior = GroundPrior(HEIGHT, 0.1, PITCH, 0.02, 0.01, 0.01)
    boxes2d = [envelope(b) for b in street]
    base = ground_hints(street, boxes2d, K, SIZE, prior, 0.01)
    worse = list(street)
    worse[1] = street[1].with_depth(street[1].depth * 1.3)  # object 1's own depth error ...
    again = ground_hints(worse, boxes2d, K, SIZE, prior, 0.01)
    assert again[1].center == pytest.approx(base[1].center, rel=1e-9)  # ... never reaches its own hint
    assert again[1].row == pytest.approx(base[1].row, rel=0.01)  # (only through its lowest corner's column)
    assert again[0].row != pytest.approx(base[0].row, rel=1e-9)  # but it moves the others' plane
    cut = [b.copy() for b in boxes2d]
    cut[0][3] = SIZE[1] - 1
    hints = ground_hints(street, cut, K, SIZE, prior, 0.01)
    assert hints[0].row is None and hints[0].center is not None
    for h, b in zip(base, street):
        assert h.row == pytest.approx(b.depth, rel=0.02) and 0 < h.row_sd < 0.2


def test_fusion_moves_towards_the_ground_by_inverse_variance():
    cal = DatasetFusion(GroundPrior(1.6, 0.1), det_scale=1.0, det_floor=0.0, use_center=False, row_floor=0.0)
    from refineany3d.refine.scene import GroundHint

    hint = GroundHint(row=11.0, row_sd=0.05, center=None, center_sd=None, n_boxes=4, chi2_dof=1.0)
    score = float(np.exp(-0.05 / np.sqrt(2)))  # detector sd 0.05 = the ground's: half-way in log depth
    move = cal.fused_log_move(10.0, score, hint)
    assert move == pytest.approx(0.5 * np.log(1.1), rel=1e-6)
    cal.shrink = 0.5
    assert cal.fused_log_move(10.0, score, hint) == pytest.approx(0.25 * np.log(1.1), rel=1e-6)
    assert cal.fused_log_move(10.0, score, None) == 0.0


def test_target_depths_respect_the_margin_and_never(street):
    prior = GroundPrior(HEIGHT, 0.05, PITCH, 0.01, 0.01, 0.01)
    noisy = [b.with_depth(b.depth * f) for b, f in zip(street, (1.08, 0.93, 1.05, 0.95, 1.1))]
    boxes2d = [envelope(b) for b in street]
    cal = DatasetFusion(prior, det_floor=0.07, rel_sd=0.07)
    t = target_depths(cal, noisy, boxes2d, [None] * 5, K, SIZE)
    moved = [(d, b, g) for d, b, g in zip(t, noisy, street) if d is not None]
    assert moved and all(abs(d - g.depth) < abs(b.depth - g.depth) for d, b, g in moved)  # every move helps here
    cal.margin = NEVER
    assert target_depths(cal, noisy, boxes2d, [None] * 5, K, SIZE) == [None] * 5


def test_the_calibration_round_trips_through_json(tmp_path):
    import json

    m = FusionModel({"SynthStreet": DatasetFusion(GroundPrior(1.6, 0.1), margin=NEVER, shrink=0.5)}, None, {"x": 1})
    (tmp_path / "f.json").write_text(json.dumps(m.to_json()))
    back = FusionModel.load(tmp_path / "f.json")
    assert back.datasets["SynthStreet"].margin == NEVER and back.datasets["SynthStreet"].shrink == 0.5
    assert back.for_dataset("Unknown") is None


def test_a_bad_calibration_file_names_the_file_and_record(tmp_path):
    from refineany3d.errors import DataError

    (tmp_path / "f.json").write_text('{"kind": "scene-fusion", "datasets": {"A": {"prior": {"height": -1}}}}')
    with pytest.raises(DataError, match=r"f\.json.*datasets\.A"):
        FusionModel.load(tmp_path / "f.json")
    (tmp_path / "g.json").write_text("[]")
    with pytest.raises(DataError, match="scene-fusion"):
        FusionModel.load(tmp_path / "g.json")

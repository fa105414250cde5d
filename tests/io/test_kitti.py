"""KITTI label / calib parsing and the KITTI <-> Omni3D round trip."""

import numpy as np
import pytest

from refineany3d.errors import DataError
from refineany3d.io.kitti import (
    KittiObject,
    box3d_to_kitti_fields,
    kitti_to_box3d,
    parse_label_line,
    read_calib_file,
    read_label_file,
    write_label_file,
)

LINE = "Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01"
CALIB = """P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_to_velo: 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
"""


def test_parse_label_and_result_lines():
    obj = parse_label_line(LINE)
    assert obj.type == "Pedestrian" and obj.hwl == (1.89, 0.48, 1.20) and obj.location == (1.84, 1.47, 8.41)
    assert obj.score is None
    assert parse_label_line(LINE + " 0.93").score == pytest.approx(0.93)
    assert obj.to_line() == LINE


@pytest.mark.parametrize(
    "line, match",
    [
        ("Car 0 0 0 1 2 3", "15 or 16 columns"),
        (LINE.replace("8.41", "abc"), "non-numeric"),
        (LINE.replace("8.41", "nan"), "NaN"),
    ],
)
def test_bad_label_lines_name_file_and_line(tmp_path, line, match):
    p = tmp_path / "000042.txt"
    p.write_text(LINE + "\n" + line + "\n")
    with pytest.raises(DataError, match=match) as e:
        read_label_file(p)
    assert "000042.txt" in str(e.value) and "line 2" in str(e.value)


def test_empty_result_file_reads_as_no_objects(tmp_path):
    p = tmp_path / "000005.txt"
    p.write_text("\n")
    assert read_label_file(p) == []


def test_calib_and_camera_offset(tmp_path):
    p = tmp_path / "000001.txt"
    p.write_text(CALIB)
    calib = read_calib_file(p)
    assert calib.P2.shape == (3, 4) and calib.P["R0_rect"].shape == (3, 3)
    delta = calib.cam_offset("p2")
    np.testing.assert_allclose(delta, [0.0599, -0.00036, 0.00275], atol=2e-4)
    np.testing.assert_array_equal(calib.cam_offset("none"), 0)
    # projecting (X + delta) with K equals projecting X with the full P2
    X = np.array([1.84, 0.525, 8.41])
    via_p2 = calib.P2 @ np.append(X, 1.0)
    via_k = calib.K @ (X + delta)
    np.testing.assert_allclose(via_k[:2] / via_k[2], via_p2[:2] / via_p2[2], atol=1e-9)


def test_calib_without_p2_is_an_error(tmp_path):
    p = tmp_path / "000001.txt"
    p.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DataError, match="no P2"):
        read_calib_file(p)


def test_kitti_omni3d_box_roundtrip():
    obj = parse_label_line(LINE)
    delta = np.array([0.06, -0.0003, 0.0027])
    box = kitti_to_box3d(obj, delta)
    np.testing.assert_allclose(box.center, np.array([1.84, 1.47 - 1.89 / 2, 8.41]) + delta)
    np.testing.assert_allclose(box.dims, [0.48, 1.89, 1.20])
    hwl, loc, ry, alpha = box3d_to_kitti_fields(box, delta)
    np.testing.assert_allclose(hwl, obj.hwl)
    np.testing.assert_allclose(loc, obj.location, atol=1e-12)
    assert ry == pytest.approx(obj.ry)
    assert alpha == pytest.approx(-0.2054, abs=1e-4)


def test_write_label_file_is_readable(tmp_path):
    objs = [
        parse_label_line(LINE),
        KittiObject("DontCare", -1, -1, -10, (1, 2, 3, 4), (-1, -1, -1), (-1000, -1000, -1000), -10),
    ]
    write_label_file(tmp_path / "x.txt", objs)
    back = read_label_file(tmp_path / "x.txt")
    assert [o.type for o in back] == ["Pedestrian", "DontCare"]
    assert back[0].to_line() == LINE

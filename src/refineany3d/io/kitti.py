"""KITTI object formats: label_2 / result txt, calib txt, and the KITTI <-> Omni3D box conversion.

KITTI label fields (devkit readme): type, truncated, occluded, alpha, bbox (x1 y1 x2 y2), h w l,
location x y z (bottom centre, rectified camera-0 frame), rotation_y, [score]. Omni3D's frame
is the camera-2 frame with K = P2[:, :3] and the box's geometric centre, so the conversion is

    center_cam = (x, y - h/2, z) + delta,   dimensions = [w, h, l],   R_cam = R_y(ry)

with the camera-2 offset delta = K^-1 P2[:, 3] by default ("p2": projecting with K then equals
projecting the KITTI location with the full P2, about (0.06, 0.0003, 0.003) m on KITTI), or 0
("none"). The reverse is location = center - delta + (0, h/2, 0), ry = atan2(-R[2,0], R[0,0]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, GeometryError
from ..geometry.box import Box3D, rotation_y, yaw_of

KITTI_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram", "Misc", "DontCare")
CAM_OFFSETS = ("p2", "none")
DEFAULT_CAM_OFFSET = "p2"

UNSET_DIMS = (-1.0, -1.0, -1.0)
UNSET_LOC = (-1000.0, -1000.0, -1000.0)
UNSET_RY = -10.0
UNSET_SENTINELS = (-1.0, -10.0, -1000.0)


@dataclass
class KittiObject:
    """One label_2 / result row. dims are KITTI's (h, w, l); location is the bottom centre."""

    type: str
    truncated: float
    occluded: int
    alpha: float
    bbox: tuple[float, float, float, float]
    hwl: tuple[float, float, float]
    location: tuple[float, float, float]
    ry: float
    score: float | None = None

    @property
    def is_dontcare(self) -> bool:
        return self.type == "DontCare"

    def to_line(self) -> str:
        """One label line in KITTI's %.2f format (score with 4 decimals when present)."""
        vals = [self.truncated, self.occluded, self.alpha, *self.bbox, *self.hwl, *self.location, self.ry]
        parts = [self.type, _fmt(vals[0]), f"{int(vals[1])}"] + [_fmt(v) for v in vals[2:]]
        if self.score is not None:
            parts.append(f"{self.score:.4f}")
        return " ".join(parts)


def _fmt(v: float) -> str:
    """%.2f, except KITTI's unset sentinels (-1, -10, -1000), which the devkit writes as integers."""
    return f"{int(v)}" if v in UNSET_SENTINELS else f"{v:.2f}"


def parse_label_line(line: str, path: str | Path = "<label>", lineno: int = 0) -> KittiObject:
    """Parse one 15-column (GT) or 16-column (result) KITTI row, with errors naming file:line."""
    f = line.split()
    if len(f) not in (15, 16):
        raise DataError(path, f"line {lineno}", f"expected 15 or 16 columns, got {len(f)}: {line.strip()!r}")
    try:
        nums = [float(v) for v in f[1:]]
    except ValueError as e:
        raise DataError(path, f"line {lineno}", f"non-numeric field ({e})") from None
    if not all(math.isfinite(v) for v in nums):
        raise DataError(path, f"line {lineno}", f"NaN/inf field in {line.strip()!r}")
    return KittiObject(
        type=f[0],
        truncated=nums[0],
        occluded=int(nums[1]),
        alpha=nums[2],
        bbox=tuple(nums[3:7]),
        hwl=tuple(nums[7:10]),
        location=tuple(nums[10:13]),
        ry=nums[13],
        score=nums[14] if len(nums) == 15 else None,
    )


def read_label_file(path: str | Path) -> list[KittiObject]:
    """All objects of a label_2 or result file (blank lines are allowed, e.g. an empty result)."""
    path = Path(path)
    lines = read_text_lines(path)
    return [parse_label_line(ln, path, i + 1) for i, ln in enumerate(lines) if ln.strip()]


def read_text_lines(path: Path) -> list[str]:
    """The lines of a KITTI text file; a binary (non-UTF-8) file is a DataError naming it."""
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as e:
        raise DataError(path, f"byte {e.start}", "not a text file (a binary file where a KITTI .txt goes?)") from None


def write_label_file(path: str | Path, objects: list[KittiObject]) -> None:
    from .atomic import atomic_write_text

    atomic_write_text(path, "".join(o.to_line() + "\n" for o in objects))


@dataclass
class KittiCalib:
    """A calib/NNNNNN.txt: P0..P3 (3x4), R0_rect (3x3), Tr_velo_to_cam, Tr_imu_to_velo (3x4)."""

    P: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def P2(self) -> np.ndarray:
        return self.P["P2"]

    @property
    def K(self) -> np.ndarray:
        """Intrinsics of camera 2: P2[:, :3]."""
        return self.P2[:, :3].copy()

    def cam_offset(self, mode: str = DEFAULT_CAM_OFFSET) -> np.ndarray:
        """delta (3,) added to rectified camera-0 coordinates to reach the Omni3D camera-2 frame."""
        if mode == "none":
            return np.zeros(3)
        if mode == "p2":
            return np.linalg.solve(self.K, self.P2[:, 3])
        raise ValueError(f"cam offset must be one of {CAM_OFFSETS}, got {mode!r}")


CALIB_SHAPES = {
    "P0": (3, 4),
    "P1": (3, 4),
    "P2": (3, 4),
    "P3": (3, 4),
    "R0_rect": (3, 3),
    "Tr_velo_to_cam": (3, 4),
    "Tr_imu_to_velo": (3, 4),
}


def read_calib_file(path: str | Path) -> KittiCalib:
    """Parse `key: values` rows; P2 is required, the others are read when present."""
    path = Path(path)
    calib = KittiCalib()
    for i, line in enumerate(read_text_lines(path)):
        if not line.strip():
            continue
        key, _, rest = line.partition(":")
        key = key.strip()
        if key not in CALIB_SHAPES:
            continue
        try:
            vals = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError as e:
            raise DataError(path, f"line {i + 1} ({key})", f"non-numeric value ({e})") from None
        shape = CALIB_SHAPES[key]
        if vals.size != shape[0] * shape[1] or not np.all(np.isfinite(vals)):
            raise DataError(
                path, f"line {i + 1} ({key})", f"expected {shape[0] * shape[1]} finite numbers, got {vals.size}"
            )
        calib.P[key] = vals.reshape(shape)
    if "P2" not in calib.P:
        raise DataError(path, None, "no P2 row")
    if calib.P2[0, 0] <= 0 or calib.P2[1, 1] <= 0:
        raise DataError(path, "P2", f"focal lengths must be positive, got {calib.P2[0, 0]}, {calib.P2[1, 1]}")
    return calib


def kitti_to_box3d(obj: KittiObject, delta: np.ndarray) -> Box3D:
    """The Omni3D box of a KITTI object (raises GeometryError for unset / non-positive sizes)."""
    h, w, l = obj.hwl
    x, y, z = obj.location
    center = np.array([x, y - h / 2.0, z]) + np.asarray(delta, dtype=np.float64)
    return Box3D(center, [w, h, l], rotation_y(obj.ry))


def box3d_to_kitti_fields(box: Box3D, delta: np.ndarray) -> tuple[tuple, tuple, float, float]:
    """(hwl, location, ry, alpha) of an Omni3D box, the inverse of kitti_to_box3d."""
    w, h, l = box.dims
    loc = box.center - np.asarray(delta, dtype=np.float64) + np.array([0.0, h / 2.0, 0.0])
    ry = wrap_angle(yaw_of(box.R))
    alpha = wrap_angle(ry - math.atan2(loc[0], loc[2]))
    return (h, w, l), tuple(loc.tolist()), ry, alpha


def wrap_angle(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return float((a + math.pi) % (2 * math.pi) - math.pi)


def observation_angle(ry: float, x: float, z: float) -> float:
    """KITTI alpha = ry - atan2(x, z), wrapped."""
    return wrap_angle(ry - math.atan2(x, z))


def check_kitti_object(obj: KittiObject, path: str | Path, lineno: int) -> None:
    """Validate the 3D part of a non-DontCare row, naming file and line."""
    if obj.is_dontcare:
        return
    if min(obj.hwl) <= 0:
        raise DataError(path, f"line {lineno} ({obj.type})", f"non-positive dimensions h,w,l = {obj.hwl}")
    try:
        rotation_y(obj.ry)
    except GeometryError as e:  # pragma: no cover - rotation_y is total on finite input
        raise DataError(path, f"line {lineno}", str(e)) from None

"""Pinhole camera of one image, in the Omni3D camera frame (+x right, +y down, +z forward).

A `Camera` is built per image from that image's own K, width and height: no K is ever shared
or carried over between images. Pixel coordinates are continuous, 0-based, with the image
spanning [0, width-1] x [0, height-1] on pixel centres, as KITTI label_2 boxes do (a box
touching the right border ends at width-1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError


@dataclass(frozen=True)
class Camera:
    """Intrinsics K (3x3, pixels) plus the image size this K belongs to."""

    K: np.ndarray
    width: int
    height: int
    _Kinv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        check_intrinsics(K, self.width, self.height)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "_Kinv", np.linalg.inv(K))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of camera-frame points (..., 3); points must have z > 0."""
        pts = np.asarray(points, dtype=np.float64)  # (..., 3)
        uvw = pts @ self.K.T  # (..., 3)
        return uvw[..., :2] / uvw[..., 2:3]

    def backproject(self, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
        """Camera-frame points (..., 3) at z = depth on the rays through pixels uv (..., 2)."""
        uv = np.asarray(uv, dtype=np.float64)
        ones = np.ones(uv.shape[:-1] + (1,))
        rays = np.concatenate([uv, ones], axis=-1) @ self._Kinv.T  # (..., 3), z = 1
        return rays * np.asarray(depth, dtype=np.float64)[..., None]

    def clip_box(self, box_xyxy: np.ndarray) -> np.ndarray:
        """Clip [x1, y1, x2, y2] boxes (..., 4) to the image [0, W-1] x [0, H-1]."""
        b = np.array(box_xyxy, dtype=np.float64)
        b[..., [0, 2]] = np.clip(b[..., [0, 2]], 0.0, self.width - 1.0)
        b[..., [1, 3]] = np.clip(b[..., [1, 3]], 0.0, self.height - 1.0)
        return b

    def scaled(self, s: float) -> Camera:
        """Camera of the image resized by s: K_s = diag(s, s, 1) K (the paper's novel-camera split)."""
        if not np.isfinite(s) or s <= 0:
            raise GeometryError(f"scale must be a positive finite number, got {s!r}")
        S = np.diag([s, s, 1.0])
        return Camera(S @ self.K, int(round(self.width * s)), int(round(self.height * s)))

    def to_json(self) -> list[list[float]]:
        return self.K.tolist()


def check_intrinsics(K: np.ndarray, width: int, height: int) -> None:
    """Raise GeometryError unless K is a finite pinhole matrix with positive focal lengths."""
    if K.shape != (3, 3):
        raise GeometryError(f"K must be 3x3, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise GeometryError(f"K has NaN/inf entries: {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise GeometryError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or abs(K[1, 0]) > 1e-9:
        raise GeometryError(f"K's last row must be [0, 0, 1] and K[1,0] = 0, got {K.tolist()}")
    if int(width) <= 0 or int(height) <= 0 or int(width) != width or int(height) != height:
        raise GeometryError(f"image size must be positive integers, got {width}x{height}")

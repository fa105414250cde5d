"""The one render function shared by curation, training and inference.

An object's crop is a square around its 2D box (bbox2D_tight, else bbox2D_proj) expanded by a
1.5x context margin and resized to 336 x 336 (paper App. "Annotation Filtering"); the crop is
computed once per object and reused for every wireframe drawn on it, so that only the
wireframe differs between samples of one object. `render_sample(crop, transform, box, K)` draws
a box's 12 edges (near-plane clipped) in green on a copy of the crop: the exact picture the
decision models see, whether the box is a perturbed GT box in training or a detector's box
being refined at inference. With `ground=GroundPlane(...)` (the VLM's optional scene overlay,
issue 12) it first draws the plane's horizon in cyan and yellow drop lines from the box's four
bottom corners to the plane: a box floating above or sunk below the ground shows at a glance.

Images here are RGB uint8 arrays (H, W, 3), the convention of PIL and HF processors.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import GeometryError
from .geometry.box import Box3D
from .geometry.camera import Camera
from .geometry.project import NEAR_PLANE, clip_edges_near

CROP_SIZE = 336
CROP_MARGIN = 1.5
WIRE_RGB = (0, 255, 0)
BOX2D_RGB = (255, 0, 0)
PAD_RGB = (0, 0, 0)
HORIZON_RGB = (0, 255, 255)
DROP_RGB = (255, 255, 0)
FAR_PX = 1e5  # a line's end points this far out, then clipped to the crop


@dataclass(frozen=True)
class GroundPlane:
    """The ground n . X = height in the camera frame (n the unit DOWN normal, height > 0 metres):
    what the scene overlay draws (refine.scene fits it from an image's other boxes)."""

    normal: tuple[float, float, float]
    height: float


@dataclass(frozen=True)
class CropSpec:
    """How an object's fixed crop is cut: a square of side margin x the 2D box's longer side,
    resized to size x size (params perturb.crop_size / crop_margin). A visual model records the
    spec it was trained on and inference cuts the same crops (`crop_of(decider)`)."""

    size: int = CROP_SIZE
    margin: float = CROP_MARGIN

    def __post_init__(self) -> None:
        if int(self.size) < 16 or not float(self.margin) >= 1.0:
            raise GeometryError(f"invalid crop spec size={self.size}, margin={self.margin} (size >= 16, margin >= 1)")

    def around(self, box_xyxy) -> CropTransform:
        return CropTransform.around_box(box_xyxy, self.margin, self.size)

    def to_dict(self) -> dict:
        return {"size": int(self.size), "margin": float(self.margin)}

    @classmethod
    def from_dict(cls, d: dict | None) -> CropSpec:
        """A recorded spec; None (a model trained before crops were recorded) = the paper's 336 px, 1.5x."""
        return cls() if not d else cls(int(d["size"]), float(d["margin"]))


PAPER_CROP = CropSpec()


def crop_of(model) -> CropSpec:
    """The crop spec a decision backend was trained on (`.crop`), else the paper's."""
    spec = getattr(model, "crop", None)
    return spec if isinstance(spec, CropSpec) else PAPER_CROP


@dataclass(frozen=True)
class CropTransform:
    """Original-image pixels -> crop pixels: u' = scale (u - x0), v' = scale (v - y0)."""

    x0: float
    y0: float
    scale: float
    size: int = CROP_SIZE

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scale) and self.scale > 0 and np.isfinite(self.x0) and np.isfinite(self.y0)):
            raise GeometryError(f"invalid crop transform x0={self.x0}, y0={self.y0}, scale={self.scale}")

    @classmethod
    def around_box(cls, box_xyxy, margin: float = CROP_MARGIN, size: int = CROP_SIZE) -> CropTransform:
        """Square crop centred on the box, side = margin x the box's longer side."""
        x1, y1, x2, y2 = (float(v) for v in box_xyxy)
        side = margin * max(x2 - x1, y2 - y1)
        if not np.isfinite(side) or side <= 0:
            raise GeometryError(f"cannot crop around a degenerate 2D box {list(box_xyxy)}")
        cx, cy = (x1 + x2) / 2.0, (y1 + y2) / 2.0
        return cls(cx - side / 2.0, cy - side / 2.0, size / side, size)

    @property
    def matrix(self) -> np.ndarray:
        """A (3, 3) with crop_px = A @ image_px (homogeneous)."""
        s = self.scale
        return np.array([[s, 0.0, -s * self.x0], [0.0, s, -s * self.y0], [0.0, 0.0, 1.0]])

    def camera(self, K: np.ndarray) -> Camera:
        """The crop's own camera: K_crop = A K, size x size pixels."""
        return Camera(self.matrix @ np.asarray(K, dtype=np.float64), self.size, self.size)

    def to_crop(self, uv: np.ndarray) -> np.ndarray:
        """Image pixels (..., 2) -> crop pixels (..., 2)."""
        return (np.asarray(uv, dtype=np.float64) - [self.x0, self.y0]) * self.scale

    def to_dict(self) -> dict:
        return {"crop_x0": self.x0, "crop_y0": self.y0, "crop_scale": self.scale, "crop_size": self.size}

    @classmethod
    def from_dict(cls, d: dict) -> CropTransform:
        return cls(float(d["crop_x0"]), float(d["crop_y0"]), float(d["crop_scale"]), int(d["crop_size"]))


def crop_image(image_rgb: np.ndarray, transform: CropTransform) -> np.ndarray:
    """The (size, size, 3) crop; parts outside the image are padded with PAD_RGB."""
    A = transform.matrix[:2]  # (2, 3)
    flags = cv2.INTER_AREA if transform.scale < 1 else cv2.INTER_LINEAR
    return cv2.warpAffine(
        image_rgb, A, (transform.size, transform.size), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=PAD_RGB
    )


def draw_box2d(
    crop_rgb: np.ndarray, transform: CropTransform, box_xyxy, color=BOX2D_RGB, thickness: int = 2
) -> np.ndarray:
    """A copy of the crop with an image-space 2D box drawn (the semantic filter's red anchor)."""
    out = crop_rgb.copy()
    (x1, y1), (x2, y2) = transform.to_crop(np.reshape(np.asarray(box_xyxy, dtype=np.float64), (2, 2)))
    cv2.rectangle(
        out, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), color, thickness, cv2.LINE_AA
    )
    return out


def wireframe_in_crop(transform: CropTransform, box: Box3D, K: np.ndarray) -> np.ndarray:
    """Crop-pixel segments (E, 2, 2) of the box's near-plane-clipped edges."""
    seg3d, _ = clip_edges_near(box.corners(), NEAR_PLANE)  # (E, 2, 3)
    if len(seg3d) == 0:
        return np.zeros((0, 2, 2))
    uvw = seg3d @ (transform.matrix @ np.asarray(K, dtype=np.float64)).T  # (E, 2, 3)
    return uvw[..., :2] / uvw[..., 2:3]


def render_sample(
    crop_rgb: np.ndarray,
    transform: CropTransform,
    box: Box3D,
    K: np.ndarray,
    color=WIRE_RGB,
    thickness: int = 2,
    ground: GroundPlane | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The decision models' input: the crop with the box's 12 edges drawn in green (over the
    ground overlay when `ground` is given). `out`: a C-contiguous array of the crop's shape to
    draw into (the loop's batch buffer) instead of a new copy."""
    if out is None:
        out = crop_rgb.copy()
    else:
        np.copyto(out, crop_rgb)
    if ground is not None:
        draw_ground(out, transform, box, K, ground)
    for p1, p2 in pixel_ends(wireframe_in_crop(transform, box, K), 1e5):
        cv2.line(out, p1, p2, color, thickness, cv2.LINE_AA)
    return out


def pixel_ends(segments: np.ndarray, limit: float) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """cv2.line's integer end points of (E, 2, 2) segments, clipped to +-limit and rounded half to
    even (as round() does) in one numpy call."""
    ends = np.rint(np.clip(segments, -limit, limit)).astype(np.int64).tolist()  # (E, 2, 2)
    return [(tuple(p1), tuple(p2)) for p1, p2 in ends]


def horizon_in_crop(transform: CropTransform, K: np.ndarray, ground: GroundPlane) -> np.ndarray | None:
    """(2, 2) crop-pixel end points of the plane's vanishing line (l = K_crop^-T n), clipped to the
    crop; None when it misses the crop."""
    a, b, c = np.linalg.solve(transform.camera(K).K.T, np.asarray(ground.normal, dtype=np.float64))
    if abs(b) >= abs(a):  # mostly horizontal: v as a function of u
        ends = [(u, -(a * u + c) / b) for u in (-FAR_PX, FAR_PX)]
    else:
        ends = [(-(b * v + c) / a, v) for v in (-FAR_PX, FAR_PX)]
    ok, p1, p2 = cv2.clipLine((0, 0, transform.size, transform.size), *[(int(u), int(v)) for u, v in ends])
    return np.array([p1, p2], dtype=np.float64) if ok else None


def drop_lines_in_crop(transform: CropTransform, box: Box3D, K: np.ndarray, ground: GroundPlane) -> np.ndarray:
    """(L, 2, 2) crop-pixel segments from the box's 4 lowest corners (along n) straight down to the plane;
    corners or feet behind the near plane are left out."""
    n = np.asarray(ground.normal, dtype=np.float64)
    corners = box.corners()  # (8, 3)
    low = corners[np.argsort(corners @ n)[-4:]]  # (4, 3) the bottom face
    feet = low + (ground.height - low @ n)[:, None] * n  # (4, 3) on n . X = h
    seg = np.stack([low, feet], axis=1)  # (4, 2, 3)
    seg = seg[(seg[..., 2] > NEAR_PLANE).all(axis=1)]
    uvw = seg @ (transform.matrix @ np.asarray(K, dtype=np.float64)).T  # (L, 2, 3)
    return uvw[..., :2] / uvw[..., 2:3]


def draw_ground(out: np.ndarray, transform: CropTransform, box: Box3D, K: np.ndarray, ground: GroundPlane) -> None:
    """Draw the horizon (cyan) and the drop lines (yellow) on `out` in place."""
    horizon = horizon_in_crop(transform, K, ground)
    if horizon is not None:
        (u1, v1), (u2, v2) = horizon
        cv2.line(out, (int(u1), int(v1)), (int(u2), int(v2)), HORIZON_RGB, 1, cv2.LINE_AA)
    for p1, p2 in pixel_ends(drop_lines_in_crop(transform, box, K, ground), FAR_PX):
        cv2.line(out, p1, p2, DROP_RGB, 1, cv2.LINE_AA)


def wireframe_extent(transform: CropTransform, box: Box3D, K: np.ndarray) -> tuple[float, float]:
    """Width and height (crop pixels) of the projected wireframe; (0, 0) if nothing is in front."""
    seg = wireframe_in_crop(transform, box, K).reshape(-1, 2)
    if len(seg) == 0:
        return 0.0, 0.0
    w, h = seg.max(0) - seg.min(0)
    return float(w), float(h)

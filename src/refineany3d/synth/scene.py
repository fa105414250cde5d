"""Scene description: camera, environment mesh, placed composite objects, lights, image look.

World frame W: x right, y DOWN (gravity), z forward (horizontal), origin on the ground (or the
table top) straight below the camera, which sits at cam_w = (0, -height, 0). The camera frame is
W rotated by pitch (down) and roll: R_wc = R_x(-pitch) R_z(roll) maps camera vectors to world
ones, p_cam = R_wc^T (p_w - cam_w). With pitch = roll = 0 the ground is the plane y = height of
the camera frame, as the foundation's convention says; indoor and tabletop cameras look down.

An object's pose: world rotation R_w = R_y(yaw) R_tilt (KITTI yaw about the vertical axis, small
pitch/roll where natural) and world centre t_w (its tight box centre); then R_cam = R_wc^T R_w and
center_cam = R_wc^T (t_w - cam_w), rounded (centre to 1e-6 m, R to 1e-9) *before* rendering, so
the picture, the depth map and the JSON all use the very same stored box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.box import LOCAL_SIGNS, Box3D
from ..geometry.camera import Camera
from .catalog import Composite
from .materials import Materials
from .mesh import Mesh, rot_x, rot_z


@dataclass
class Light:
    """Ambient rgb, a directional sun (world direction towards the light) and a point light."""

    ambient: np.ndarray
    sun_dir_w: np.ndarray
    sun_rgb: np.ndarray
    point_w: np.ndarray
    point_rgb: np.ndarray
    falloff: float


@dataclass
class Look:
    """Image formation: per-channel gain (exposure x white balance), blur, vignette, sensor noise."""

    gain: np.ndarray  # (3,) rgb
    blur_sigma: float
    vignette: float
    noise_sigma: float  # in 8-bit levels
    noise_offset: tuple[int, int]
    sky: np.ndarray  # (8,) horizon rgb, zenith rgb, fog distance (m, 0 = none), cloud amount


@dataclass
class Footprint:
    """Oriented rectangle on the ground (x, z): centre, unit axes (2, 2) and half extents (2,)."""

    centre: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def corners(self) -> np.ndarray:
        s = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)
        return self.centre + (s * self.half) @ self.axes  # (4, 2)

    def overlaps(self, other: Footprint, margin: float = 0.0) -> bool:
        """Separating-axis test of two oriented rectangles grown by margin."""
        d = other.centre - self.centre
        reach = float(np.sqrt(self.half @ self.half) + np.sqrt(other.half @ other.half)) + margin
        if d @ d > reach * reach:  # bounding circles apart: cheap early out
            return False
        for ax in np.concatenate([self.axes, other.axes]):
            ra = np.abs(self.axes @ ax) @ self.half + margin
            rb = np.abs(other.axes @ ax) @ other.half
            if abs(d @ ax) > ra + rb:
                return False
        return True

    def contains(self, other: Footprint, inset: float = 0.0) -> bool:
        """All corners of other inside self shrunk by inset."""
        local = (other.corners() - self.centre) @ self.axes.T  # (4, 2) in self's axes
        return bool(np.all(np.abs(local) <= self.half - inset))


@dataclass
class PlacedObject:
    """A composite with its world pose and (rounded) camera-frame box."""

    comp: Composite
    R_w: np.ndarray
    t_w: np.ndarray
    yaw: float
    footprint: Footprint
    support: int = -1  # index of the object it stands on, -1 = ground
    box: Box3D | None = None  # camera-frame box (set by Scene.finalise)

    @property
    def name(self) -> str:
        return self.comp.category.name

    def top_y(self) -> float:
        """World y of the top of the tight box (y is down, so this is its minimum)."""
        return float(self.t_w[1] - self.comp.dims[1] / 2)


@dataclass
class Scene:
    regime: str
    camera: Camera
    R_wc: np.ndarray
    cam_w: np.ndarray
    env: Mesh  # world frame
    materials: Materials
    light: Light
    look: Look
    objects: list[PlacedObject] = field(default_factory=list)
    obstacles: list[Footprint] = field(default_factory=list)
    hidden_dropped: int = 0  # objects left out because other objects hid them completely

    @property
    def R_cw(self) -> np.ndarray:
        return self.R_wc.T

    def to_cam(self, p_w: np.ndarray) -> np.ndarray:
        return (np.asarray(p_w) - self.cam_w) @ self.R_wc  # (..., 3), = R_cw (p - c)

    def finalise(self) -> None:
        """Round and store each object's camera-frame box (what is rendered and annotated)."""
        for obj in self.objects:
            R = np.round(self.R_cw @ obj.R_w, 9)
            centre = np.round(self.to_cam(obj.t_w), 6)
            obj.box = Box3D(centre, obj.comp.dims, R)


def camera_rotation(pitch: float, roll: float) -> np.ndarray:
    """R_wc of a camera pitched down by `pitch` and rolled by `roll` (radians)."""
    return rot_x(-pitch) @ rot_z(roll)


def object_rotation(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """World rotation of an object: KITTI R_y(yaw) after a small tilt about local z (pitch) and x (roll)."""
    c, s = np.cos(yaw), np.sin(yaw)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return Ry @ rot_z(pitch) @ rot_x(roll)


def footprint_of(dims_whl: np.ndarray, R_w: np.ndarray, t_w: np.ndarray, yaw: float) -> Footprint:
    """Ground rectangle around the tight box's 8 corners, aligned with the yaw axes."""
    w, h, l = dims_whl
    corners = (LOCAL_SIGNS * [l / 2, h / 2, w / 2]) @ R_w.T + t_w  # (8, 3) world
    axes = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])  # rows: local x, local z in (x, z)
    xz = corners[:, [0, 2]] - t_w[[0, 2]]
    proj = xz @ axes.T  # (8, 2)
    lo, hi = proj.min(0), proj.max(0)
    centre = t_w[[0, 2]] + ((lo + hi) / 2) @ axes
    return Footprint(centre, axes, (hi - lo) / 2)


def pose_on_plane(comp: Composite, x: float, z: float, yaw: float, plane_y: float, tilt=(0.0, 0.0)):
    """R_w and t_w of an object whose lowest vertex touches the horizontal plane y = plane_y."""
    R_w = object_rotation(yaw, *tilt)
    lowest = float((comp.mesh.positions().reshape(-1, 3) @ R_w.T)[:, 1].max())  # y down: max = lowest
    return R_w, np.array([x, plane_y - lowest, z])

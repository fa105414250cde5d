"""Render a Scene through a Camera: z-buffer, shading, image formation, depth map.

`render(scene, camera)` rasterises all object triangles (in object order, so each object's
triangles are one contiguous run) and then the environment, into one z-buffer. The camera may
be the scene's own or a rescaled one (novel-camera split, K_s = diag(s, s, 1) K): the scene is
the same, the picture is re-rendered, not resampled.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry.camera import Camera
from . import raster
from .mesh import Mesh
from .scene import Scene
from .textures import sensor_noise_tile, texture_bank

RASTER_NEAR = 0.05  # metres: environment triangles are clipped here (objects are always beyond MIN_Z)
GAMMA_LUT = np.clip(255.0 * np.linspace(0.0, 1.0, 4096) ** (1 / 2.2), 0, 255).astype(np.float32)


@dataclass
class Frame:
    """One rendered view."""

    image: np.ndarray  # (H, W, 3) uint8 BGR
    depth: np.ndarray  # (H, W) float32 metres, 0 where no surface (sky)
    tid: np.ndarray  # (H, W) int32 triangle id, -1 = none
    tri_obj: np.ndarray  # (T,) int32 object index per triangle, -1 = environment
    sx: np.ndarray  # (T, 3) pixel x of the (clipped) triangles
    sy: np.ndarray  # (T, 3) pixel y
    obj_tris: np.ndarray  # (N, 2) [first, end) triangle range per object


def scene_triangles(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All triangles in the camera frame: objects first (object order), then the environment."""
    meshes, owners = [], []
    for k, obj in enumerate(scene.objects):
        meshes.append(obj.comp.mesh.transformed(obj.box.R, obj.box.center))
        owners.append(np.full(obj.comp.mesh.n_tris, k, np.int32))
    meshes.append(scene.env.transformed(scene.R_cw, -scene.R_cw @ scene.cam_w))
    owners.append(np.full(scene.env.n_tris, -1, np.int32))
    mesh = Mesh.concat(meshes)
    return mesh.verts, mesh.mats, np.concatenate(owners)


def light_vector(scene: Scene) -> np.ndarray:
    """The shader's light array (16,) in the camera frame (see raster.shade)."""
    L = scene.light
    sun = scene.R_cw @ L.sun_dir_w
    point = scene.to_cam(L.point_w)
    return np.concatenate([L.ambient, sun / np.linalg.norm(sun), L.sun_rgb, point, L.point_rgb, [L.falloff]])


def shadow_blobs(scene: Scene, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Contact-shadow blobs (n, 7) and their pixel regions (n, 4) for objects on the ground."""
    blobs, rects = [], []
    for obj in scene.objects:
        if obj.support >= 0:
            continue
        fp = obj.footprint
        soft = 0.12 * float(min(fp.half)) + 0.03 * float(obj.comp.dims[1]) + 0.02
        rect = blob_rect(scene, camera, fp, 2.5 * soft)
        if rect is None:
            continue
        blobs.append([fp.centre[0], fp.centre[1], fp.half[0], fp.half[1], obj.yaw, soft, 0.55])
        rects.append(rect)
    return np.array(blobs, np.float64).reshape(-1, 7), np.array(rects, np.int64).reshape(-1, 4)


def blob_rect(scene: Scene, camera: Camera, fp, grow: float) -> list[int] | None:
    """Pixel rectangle of a footprint grown by `grow` metres on the ground (whole image width and
    the rows below the near point when part of it is behind the camera)."""
    grown = type(fp)(fp.centre, fp.axes, fp.half + grow).corners()  # (4, 2) world x, z
    pts = scene.to_cam(np.stack([grown[:, 0], np.zeros(4), grown[:, 1]], axis=1))  # (4, 3)
    if np.all(pts[:, 2] <= RASTER_NEAR):
        return None
    if np.any(pts[:, 2] <= RASTER_NEAR):
        front = pts[pts[:, 2] > RASTER_NEAR]
        top = float(camera.project(front)[:, 1].min())
        box = np.array([0.0, top, camera.width - 1.0, camera.height - 1.0])
    else:
        uv = camera.project(pts)
        box = np.concatenate([uv.min(0), uv.max(0)])
    if box[2] < 0 or box[3] < 0 or box[0] > camera.width - 1 or box[1] > camera.height - 1:
        return None
    r = camera.clip_box(box)
    return [int(np.floor(r[0])), int(np.floor(r[1])), int(np.ceil(r[2])), int(np.ceil(r[3]))]


def render(scene: Scene, camera: Camera | None = None) -> Frame:
    """Rasterise, shade and expose the scene; returns the image, the metric depth map and the buffers."""
    cam = scene.camera if camera is None else camera
    verts, mats, objs = scene_triangles(scene)
    verts, mats, objs = raster.clip_near(verts, mats, objs, RASTER_NEAR)
    sx, sy, iz = raster.project(verts, cam.fx, cam.fy, cam.cx, cam.cy)
    H, W = cam.height, cam.width
    invz = np.zeros((H, W))
    tid = np.full((H, W), -1, np.int32)
    bary = np.zeros((H, W, 2), np.float32)
    raster.rasterize(sx, sy, iz, H, W, invz, tid, bary)
    materials = scene.materials.array()
    Kinv = np.linalg.inv(cam.K)
    shadow = np.ones((H, W), np.float32)
    blobs, rects = shadow_blobs(scene, cam)
    raster.contact_shadows(invz, tid, mats, materials, Kinv, scene.R_wc, scene.cam_w, blobs, rects, shadow)
    rgb = np.zeros((H, W, 3), np.float32)
    raster.shade(
        invz,
        tid,
        bary,
        verts,
        mats,
        materials,
        texture_bank(),
        shadow,
        light_vector(scene),
        scene.look.sky,
        Kinv,
        scene.R_wc,
        cam.fx,
        rgb,
    )
    image = expose(rgb, scene, cam)
    depth = np.where(tid >= 0, 1.0 / np.maximum(invz, 1e-12), 0.0).astype(np.float32)
    counts = np.bincount(objs[objs >= 0], minlength=len(scene.objects))  # objects come first, in order
    ends = np.cumsum(counts)
    return Frame(image, depth, tid, objs, sx, sy, np.stack([ends - counts, ends], axis=1))


def expose(rgb: np.ndarray, scene: Scene, cam: Camera) -> np.ndarray:
    """Lens blur (scaled with the image), exposure, vignette, gamma and sensor noise -> uint8 BGR."""
    look = scene.look
    sigma = look.blur_sigma * max(cam.width / 640.0, 0.5)
    rgb = cv2.GaussianBlur(rgb, (0, 0), sigma)
    out = np.empty(rgb.shape, np.uint8)
    raster.finish(
        rgb,
        look.gain.astype(np.float32),
        GAMMA_LUT,
        sensor_noise_tile(),
        look.noise_offset[0],
        look.noise_offset[1],
        look.noise_sigma,
        look.vignette,
        out,
    )
    return out

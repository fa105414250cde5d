"""Omni3D annotations measured on the render (spec §1.2), one per placed object.

Definitions (also in docs/synthetic.md):
  * visible pixels: pixels whose nearest surface belongs to the object (the z-buffer's id pass);
  * unoccluded pixels: pixels the object covers when it is rasterised alone, inside the image
    (same inside test as the main pass, so visible is a subset of unoccluded);
  * bbox2D_tight: [min x, min y, max x, max y] of the visible pixels' centres (inclusive pixel
    indices, like Camera.clip_box's [0, W-1] x [0, H-1]); [-1, -1, -1, -1] when none is visible;
  * bbox2D_proj / bbox2D_trunc: envelope of the projected cuboid (near-plane clipped) and that
    envelope clipped to the image (geometry.projected_envelope / truncated_envelope);
  * visibility = visible / unoccluded pixels (0 when the object covers no pixel centre);
  * truncation = 1 - (unoccluded silhouette inside the image) / (whole unoccluded silhouette on
    the unbounded image plane), from an alone pass over the whole silhouette (on a coarser grid
    when it is larger than TRUNC_CELLS pixels); 0 when the projected cuboid lies inside the image
    (and 1 - area(bbox2D_trunc) / area(bbox2D_proj) for a silhouette too thin to cover any grid point);
  * segmentation_pts = lidar_pts = the visible pixel count (every visible pixel has a metric
    depth in the depth map, as a dense LiDAR return would); depth_error = -1 (not measured:
    the depth map is exact by construction).
Objects never end up behind the camera (behind_camera false) and always have a valid 3D box
(valid3D true). Objects other objects hide completely are left out of the scene beforehand
(layout.drop_hidden); one hidden by the environment is kept, with visibility 0 and a -1 tight box.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.box import Box3D
from ..geometry.camera import Camera
from ..geometry.project import geometric_truncation, projected_envelope, truncated_envelope
from . import raster
from .render import Frame
from .scene import Scene

UNSET = [-1.0, -1.0, -1.0, -1.0]
TRUNC_CELLS = 640 * 480  # grid budget of the whole-silhouette pass


def unoccluded_pixels(frame: Frame, k: int, env: np.ndarray, cam: Camera) -> int:
    """Pixels object k covers alone inside the image (the visibility denominator)."""
    j0, i0 = max(int(math.floor(env[0])), 0), max(int(math.floor(env[1])), 0)
    j1, i1 = min(int(math.ceil(env[2])), cam.width - 1), min(int(math.ceil(env[3])), cam.height - 1)
    if j1 < j0 or i1 < i0:
        return 0
    t0, t1 = frame.obj_tris[k]
    mask = raster.coverage(frame.sx, frame.sy, t0, t1, float(j0), float(i0), 1.0, i1 - i0 + 1, j1 - j0 + 1)
    return int(mask.sum())


def silhouette_truncation(frame: Frame, k: int, box: Box3D, env: np.ndarray, cam: Camera) -> float:
    """1 - inside / total of object k's alone silhouette over its whole projected envelope (the
    box-based 1 - area(trunc) / area(proj) when the silhouette covers no grid point at all)."""
    if env[0] >= -0.5 and env[1] >= -0.5 and env[2] <= cam.width - 0.5 and env[3] <= cam.height - 0.5:
        return 0.0
    stride = max(1.0, math.sqrt((env[2] - env[0] + 1) * (env[3] - env[1] + 1) / TRUNC_CELLS))
    x_lo, y_lo = math.floor(env[0]), math.floor(env[1])
    wc = int(math.ceil((env[2] - x_lo) / stride)) + 1
    hc = int(math.ceil((env[3] - y_lo) / stride)) + 1
    t0, t1 = frame.obj_tris[k]
    mask = raster.coverage(frame.sx, frame.sy, t0, t1, float(x_lo), float(y_lo), stride, hc, wc)
    total = int(mask.sum())
    if total == 0:
        return geometric_truncation(box, cam)
    xs = x_lo + np.arange(wc) * stride  # (wc,)
    ys = y_lo + np.arange(hc) * stride  # (hc,)
    inside = mask[np.ix_((ys >= -0.5) & (ys < cam.height - 0.5), (xs >= -0.5) & (xs < cam.width - 0.5))].sum()
    return float(1.0 - inside / total)


def annotate(scene: Scene, cam: Camera, frame: Frame) -> list[dict]:
    """Omni3D annotation fields (without ids) of every object of the scene, in object order."""
    count, tight = raster.object_stats(frame.tid, frame.tri_obj, len(scene.objects))
    anns = []
    for k, obj in enumerate(scene.objects):
        box: Box3D = obj.box
        env = projected_envelope(box, cam)
        trunc_env = truncated_envelope(box, cam)
        unocc = unoccluded_pixels(frame, k, env, cam)
        visible = int(count[k])
        ann = {
            "category_id": obj.comp.category.category_id,
            "category_name": obj.name,
            "valid3D": True,
            "bbox2D_tight": [float(v) for v in tight[k]] if visible else list(UNSET),
            "bbox2D_proj": [round(float(v), 4) for v in env],
            "bbox2D_trunc": [round(float(v), 4) for v in trunc_env] if trunc_env is not None else list(UNSET),
            **box_fields(box),
            "behind_camera": bool(box.is_behind()),
            "visibility": round(visible / unocc, 6) if unocc else 0.0,
            "truncation": round(silhouette_truncation(frame, k, box, env, cam), 6),
            "segmentation_pts": visible,
            "lidar_pts": visible,
            "depth_error": -1.0,
        }
        anns.append(ann)
    return anns


def box_fields(box: Box3D) -> dict:
    """center_cam, dimensions, R_cam and bbox3D_cam (corners from exactly those values)."""
    return {
        "bbox3D_cam": np.round(box.corners(), 6).tolist(),
        "center_cam": box.center.tolist(),
        "dimensions": box.dims.tolist(),
        "R_cam": box.R.tolist(),
    }

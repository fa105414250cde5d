"""Geometry: cameras, boxes, projection and exact box IoUs, in the Omni3D camera frame."""

from .box import EDGES, HEADING_FACE, LOCAL_SIGNS, Box3D, check_rotation, cuboid_corners, rotation_y, yaw_of
from .camera import Camera
from .iou import box3d_iou, box3d_volume, iou_2d, kitti_3d_iou, kitti_bev_iou
from .project import (
    NEAR_PLANE,
    clip_edges_near,
    corners_batch_project,
    geometric_truncation,
    projected_envelope,
    truncated_envelope,
    wireframe_segments,
)

__all__ = [
    "EDGES",
    "HEADING_FACE",
    "LOCAL_SIGNS",
    "NEAR_PLANE",
    "Box3D",
    "Camera",
    "box3d_iou",
    "box3d_volume",
    "check_rotation",
    "clip_edges_near",
    "corners_batch_project",
    "cuboid_corners",
    "geometric_truncation",
    "iou_2d",
    "kitti_3d_iou",
    "kitti_bev_iou",
    "projected_envelope",
    "rotation_y",
    "truncated_envelope",
    "wireframe_segments",
    "yaw_of",
]

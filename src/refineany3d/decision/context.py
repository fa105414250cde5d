"""The camera-aware context of a decision query (issue 12, item 5): what a scale-normalised crop hides.

Every crop is resized to one fixed size, so an image-only model sees neither where the object
lies in the camera nor how large it is in the image: a box a few percent too large and one a few
percent too close draw the same wireframe. CAM-Convs (Facil et al., CVPR 2019) give the network
the camera as input; here it is f-normalised, so that a new focal length (the Novel Camera split)
changes nothing the model reads except through the geometry itself:

    ray_x, ray_y          the viewing ray (x/z, y/z) through the crop centre: ((u - cx) / fx, (v - cy) / fy)
    span_x, span_y        half the crop's side in ray units (side / 2 fx, side / 2 fy); the CNN turns
                          ray + span x its CoordConv grid into two ray-direction input channels
    log_span              log of the mean half-span: the object's angular size (crop = margin x 2D box)
    log_depth_over_size   log(d / s_obj) of the box being judged

A left-right mirror of the picture negates ray_x only (`mirror_context`). Torch-free: the ONNX
backend computes it per query from what every backend receives (K, the crop transform, the box),
never from a GT-only field.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..geometry.box import Box3D
from ..render import CropTransform

CONTEXT_FEATURES = ("ray_x", "ray_y", "span_x", "span_y", "log_span", "log_depth_over_size")


def context_vector(K: np.ndarray, transform: CropTransform, box: Box3D) -> np.ndarray:
    """(C,) float32 context of one object's crop and current box (order: CONTEXT_FEATURES)."""
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    half = transform.size / (2.0 * transform.scale)  # half the crop's side, image pixels
    u, v = transform.x0 + half, transform.y0 + half  # crop centre, image pixels
    sx, sy = half / fx, half / fy
    ctx = [(u - cx) / fx, (v - cy) / fy, sx, sy, np.log(0.5 * (sx + sy)), np.log(box.depth / box.s_obj)]
    return np.asarray(ctx, dtype=np.float32)


def context_matrix(Ks: Sequence[np.ndarray], transforms: Sequence[CropTransform], boxes: Sequence[Box3D]) -> np.ndarray:
    """(B, C) float32 contexts of a batch."""
    rows = [context_vector(K, t, b) for K, t, b in zip(Ks, transforms, boxes)]
    return np.stack(rows) if rows else np.zeros((0, len(CONTEXT_FEATURES)), np.float32)


def mirror_context(ctx: np.ndarray) -> np.ndarray:
    """The context of the left-right mirrored picture: the ray's x flips sign, nothing else changes."""
    out = np.array(ctx, dtype=np.float32, copy=True)
    out[..., 0] = -out[..., 0]
    return out


__all__ = ["CONTEXT_FEATURES", "context_matrix", "context_vector", "mirror_context"]

"""The decision models' input and output codec, free of torch: the ONNX backend (CPU runs, CI)
imports only this and onnxruntime, so a refine run never pays torch's import (~0.6 GB RSS).

    x = preprocess(rendered, size)      # (B, 3, size, size) float32 in [0, 1]
    actions = decode(dir_logits, mag_logits)
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from ..actions import Action, Direction, Magnitude

DIRECTIONS = (Direction.CLOSER, Direction.OK, Direction.FARTHER)  # head index -> direction
MAGNITUDES = (Magnitude.SMALL, Magnitude.MEDIUM, Magnitude.LARGE)  # head index -> magnitude


INPUT_NAME = "image"  # the exported graph's image input
CONTEXT_NAME = "context"  # the camera-aware variant's second input (refineany3d.decision.context)


def feeds(x: np.ndarray, ctx: np.ndarray | None, names: tuple[str, str] = (INPUT_NAME, CONTEXT_NAME)) -> dict:
    """onnxruntime's inputs: the image batch, and the context batch for a camera-aware model."""
    out = {names[0]: np.ascontiguousarray(x, dtype=np.float32)}
    if ctx is not None:
        out[names[1]] = np.ascontiguousarray(ctx, dtype=np.float32)
    return out


def preprocess(images: Sequence[np.ndarray], size: int, threads: int = 1) -> np.ndarray:
    """Rendered samples (each (336, 336, 3) RGB uint8) -> (B, 3, size, size) float32 in [0, 1].

    The area downscale is the loop's largest CPU cost (about 1 ms per 336 px crop, more than the
    CNN itself). Where it is exact, the batch is resized as ONE image, the crops stacked vertically
    (`stackable`), so that OpenCV can spread it over `threads` cores; the result is bit-identical
    to resizing each crop alone (a test checks it)."""
    out = np.empty((len(images), 3, size, size), dtype=np.float32)
    small = downscale(images, size, threads)  # (B, size, size, 3) uint8
    np.multiply(small.transpose(0, 3, 1, 2), np.float32(1.0 / 255.0), out=out)  # = float32(x) * float32(1 / 255)
    return out


def downscale(images: Sequence[np.ndarray], size: int, threads: int = 1) -> np.ndarray:
    """(B, size, size, 3) uint8: each image area-resized to size x size (INTER_AREA)."""
    if not images:
        return np.zeros((0, size, size, 3), np.uint8)
    side = images[0].shape[0]
    if not stackable(images, size):
        return np.stack([one_downscale(img, size) for img in images])
    if side == size:
        return np.stack(images)
    tall = stacked_view(images)
    if tall is None:
        tall = np.concatenate(images, axis=0)  # (B * S, S, 3)
    before = cv2.getNumThreads()
    cv2.setNumThreads(max(1, int(threads)))
    try:
        tall = cv2.resize(tall, (size, size * len(images)), interpolation=cv2.INTER_AREA)
    finally:
        cv2.setNumThreads(before)
    return tall.reshape(len(images), size, size, 3)


def one_downscale(img: np.ndarray, size: int) -> np.ndarray:
    if img.shape[0] == size and img.shape[1] == size:
        return img
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)


def stacked_view(images: Sequence[np.ndarray]) -> np.ndarray | None:
    """(B * S, S, 3) the images as one array WITHOUT a copy when they are consecutive views of one
    C-contiguous buffer (the refinement loop renders a step's crops so: refine.loop.make_queries);
    None otherwise."""
    base, first = images[0].base, images[0]
    if base is None or not base.flags.c_contiguous or base.dtype != np.uint8:
        return None
    start = first.__array_interface__["data"][0] - base.__array_interface__["data"][0]
    for k, img in enumerate(images):
        if img.base is not base or not img.flags.c_contiguous:
            return None
        if img.__array_interface__["data"][0] - base.__array_interface__["data"][0] != start + k * first.nbytes:
            return None
    flat = base.reshape(-1)
    if start < 0 or start + len(images) * first.nbytes > flat.size:
        return None
    return flat[start : start + len(images) * first.nbytes].reshape(len(images) * first.shape[0], *first.shape[1:])


def stackable(images: Sequence[np.ndarray], size: int) -> bool:
    """True when the stacked resize equals the per-image one bit for bit: all images square, of
    one side S and uint8 RGB, and S / size a dyadic fraction (336 / 128 = 21 / 8; 336 / 96 = 7 / 2),
    so every source coordinate OpenCV computes for output row k * size + j is exactly k * S plus
    the one it computes for row j of a single image."""
    side = images[0].shape
    if len(side) != 3 or side[0] != side[1] or side[2] != 3:
        return False
    if any(img.shape != side or img.dtype != np.uint8 for img in images):
        return False
    ratio = side[0] / size
    return ratio >= 1.0 and float(ratio * 2**16).is_integer()


def softmax(logits: np.ndarray) -> np.ndarray:
    """(B, K) row-wise probabilities of (B, K) logits (a head's raw output)."""
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def decode(dir_logits: np.ndarray, mag_logits: np.ndarray) -> list[Action]:
    """Head logits (B, 3), (B, 3) -> actions: argmax direction; argmax magnitude unless ok."""
    actions = []
    for d, m in zip(np.argmax(dir_logits, axis=1), np.argmax(mag_logits, axis=1)):
        direction = DIRECTIONS[int(d)]
        actions.append(Action(direction) if direction is Direction.OK else Action(direction, MAGNITUDES[int(m)]))
    return actions


__all__ = ["DIRECTIONS", "MAGNITUDES", "decode", "downscale", "preprocess", "softmax"]

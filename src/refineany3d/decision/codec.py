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


def preprocess(images: Sequence[np.ndarray], size: int) -> np.ndarray:
    """Rendered samples (each (336, 336, 3) RGB uint8) -> (B, 3, size, size) float32 in [0, 1]."""
    out = np.empty((len(images), 3, size, size), dtype=np.float32)
    for i, img in enumerate(images):
        small = img if img.shape[0] == size else cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        out[i] = small.transpose(2, 0, 1)
    out *= 1.0 / 255.0
    return out


def decode(dir_logits: np.ndarray, mag_logits: np.ndarray) -> list[Action]:
    """Head logits (B, 3), (B, 3) -> actions: argmax direction; argmax magnitude unless ok."""
    actions = []
    for d, m in zip(np.argmax(dir_logits, axis=1), np.argmax(mag_logits, axis=1)):
        direction = DIRECTIONS[int(d)]
        actions.append(Action(direction) if direction is Direction.OK else Action(direction, MAGNITUDES[int(m)]))
    return actions


__all__ = ["DIRECTIONS", "MAGNITUDES", "decode", "preprocess"]

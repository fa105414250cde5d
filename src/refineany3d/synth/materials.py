"""Per-scene material table: base colour, texture, amplitude, scale and flags per material.

A material row is 8 float32: r, g, b (linear, 0..1), texture id (textures.NAMES), amplitude,
scale (texture tiles per metre), flags, spare. Flags: EMISSIVE (the colour is radiance, not lit:
windows to the outside, screens, lamps), RECEIVES_SHADOW (ground-like surfaces that get the
objects' soft contact shadows).
"""

from __future__ import annotations

import numpy as np

from . import textures as tx

EMISSIVE = 1
RECEIVES_SHADOW = 2
MAT_DIM = 8


class Materials:
    """Append-only material table of one scene; `add` returns the row index."""

    def __init__(self) -> None:
        self._rows: list[list[float]] = []

    def add(self, rgb, tex: int = tx.FLAT, amp: float = 0.0, scale: float = 1.0, flags: int = 0) -> int:
        r, g, b = (float(c) for c in rgb)
        self._rows.append([r, g, b, float(tex), float(amp), float(scale), float(flags), 0.0])
        return len(self._rows) - 1

    def array(self) -> np.ndarray:
        return np.array(self._rows, dtype=np.float32).reshape(-1, MAT_DIM)  # (M, 8)

    def __len__(self) -> int:
        return len(self._rows)


def jitter(rng: np.random.Generator, rgb, amount: float = 0.08) -> np.ndarray:
    """A colour with a small random brightness and hue change, clipped to [0, 1]."""
    rgb = np.asarray(rgb, dtype=np.float64)
    tint = 1.0 + np.clip(rng.normal(0, amount / 2, 3), -amount, amount)  # relative: keeps greys grey-ish
    return np.clip(rgb * rng.uniform(1 - amount, 1 + amount) * tint, 0.0, 1.0)


def pick(rng: np.random.Generator, palette) -> np.ndarray:
    """One colour of a palette (list of rgb), jittered."""
    return jitter(rng, palette[int(rng.integers(len(palette)))])


# Linear-RGB palettes (they are gamma encoded on output, so these look brighter in the image).
CAR_PAINT = [
    (0.75, 0.75, 0.75),
    (0.02, 0.02, 0.025),
    (0.35, 0.36, 0.38),
    (0.5, 0.03, 0.03),
    (0.03, 0.08, 0.35),
    (0.8, 0.8, 0.78),
    (0.12, 0.12, 0.13),
    (0.04, 0.2, 0.08),
    (0.55, 0.4, 0.1),
]
TRUCK_PAINT = [(0.8, 0.8, 0.8), (0.6, 0.1, 0.05), (0.05, 0.15, 0.45), (0.7, 0.5, 0.05), (0.2, 0.3, 0.2)]
CLOTHES = [
    (0.05, 0.05, 0.08),
    (0.1, 0.12, 0.3),
    (0.4, 0.05, 0.05),
    (0.5, 0.5, 0.5),
    (0.25, 0.18, 0.1),
    (0.05, 0.2, 0.1),
    (0.7, 0.6, 0.45),
    (0.02, 0.02, 0.02),
    (0.6, 0.3, 0.05),
]
SKIN = [(0.8, 0.55, 0.4), (0.55, 0.35, 0.22), (0.3, 0.18, 0.1), (0.9, 0.7, 0.55)]
WOOD = [(0.45, 0.27, 0.12), (0.3, 0.17, 0.07), (0.6, 0.42, 0.22), (0.2, 0.12, 0.06), (0.7, 0.55, 0.35)]
FABRIC = [
    (0.35, 0.35, 0.38),
    (0.1, 0.15, 0.35),
    (0.45, 0.08, 0.08),
    (0.6, 0.55, 0.45),
    (0.15, 0.25, 0.15),
    (0.08, 0.08, 0.08),
    (0.5, 0.35, 0.2),
]
PAINTED = [(0.85, 0.85, 0.82), (0.15, 0.15, 0.15), (0.6, 0.6, 0.62), (0.3, 0.4, 0.55), (0.75, 0.7, 0.6)]
BRIGHT = [
    (0.8, 0.1, 0.05),
    (0.05, 0.3, 0.7),
    (0.9, 0.75, 0.05),
    (0.1, 0.55, 0.15),
    (0.85, 0.85, 0.85),
    (0.05, 0.05, 0.05),
    (0.55, 0.1, 0.5),
    (0.9, 0.4, 0.05),
]
METAL = [(0.55, 0.56, 0.58), (0.3, 0.3, 0.32), (0.7, 0.7, 0.72)]
WALL = [(0.8, 0.78, 0.72), (0.75, 0.75, 0.78), (0.7, 0.62, 0.5), (0.55, 0.65, 0.6), (0.85, 0.8, 0.65), (0.6, 0.6, 0.65)]
FACADE = [
    (0.7, 0.65, 0.55),
    (0.55, 0.35, 0.25),
    (0.75, 0.75, 0.75),
    (0.5, 0.5, 0.55),
    (0.8, 0.7, 0.5),
    (0.4, 0.3, 0.25),
]
GLASS = (0.02, 0.03, 0.045)
RUBBER = (0.02, 0.02, 0.02)

"""Procedural, tileable greyscale textures (mean about 0.5) with a small blur pyramid.

A material modulates its base colour by a texture t in [0, 1]: albedo = rgb * (1 + amp (2 t - 1)).
Textures are fixed (generated from a constant seed), so every image and every process sees the
same tiles; what varies per scene is which texture a material uses, its colour, amplitude and
scale (tiles per metre). Level l of the pyramid is level 0 blurred by sigma = 2^l texels; the
shader picks the level from the texel footprint of a pixel (a cheap mip-map against aliasing).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

SIZE = 256  # texels per tile side
LEVELS = 4  # blur pyramid levels

FLAT, GRAIN, BLOTCH, WOOD, TILES, FABRIC, WINDOWS, STRIPES, PLANKS, LEAVES, DASH = range(11)
NAMES = ("flat", "grain", "blotch", "wood", "tiles", "fabric", "windows", "stripes", "planks", "leaves", "dash")


def periodic_noise(rng: np.random.Generator, cells: int, size: int = SIZE) -> np.ndarray:
    """Tileable value noise (size, size) in about [-1, 1]: a random cells x cells grid upsampled
    with wrap-around (tile 3x3, cubic resize, keep the middle)."""
    grid = rng.uniform(-1.0, 1.0, (cells, cells)).astype(np.float32)  # (c, c)
    big = cv2.resize(np.tile(grid, (3, 3)), (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
    return big[size : 2 * size, size : 2 * size]  # (S, S)


def fractal(rng: np.random.Generator, base_cells: int, octaves: int, gain: float = 0.5) -> np.ndarray:
    """Sum of `octaves` periodic noises, each twice as fine and `gain` times as strong."""
    out, amp, total = np.zeros((SIZE, SIZE), np.float32), 1.0, 0.0
    for o in range(octaves):
        out += amp * periodic_noise(rng, min(base_cells * 2**o, SIZE))
        total, amp = total + amp, amp * gain
    return out / total  # (S, S)


def normalise(t: np.ndarray, contrast: float = 1.0) -> np.ndarray:
    """Shift to mean 0.5, scale so 3 sigma spans +-0.5*contrast, clip to [0, 1]."""
    t = (t - t.mean()) / (3.0 * t.std() + 1e-9)
    return np.clip(0.5 + 0.5 * contrast * t, 0.0, 1.0).astype(np.float32)


def grid_coords() -> tuple[np.ndarray, np.ndarray]:
    """Texel coordinates in [0, 1): u along columns, v along rows, each (S, S)."""
    c = (np.arange(SIZE, dtype=np.float32) + 0.5) / SIZE
    return np.meshgrid(c, c)


def wood(rng: np.random.Generator) -> np.ndarray:
    """Grain along u: rings of a noisy v coordinate plus fibres stretched along u."""
    u, v = grid_coords()
    warp = periodic_noise(rng, 4)
    rings = np.sin(2 * np.pi * (6 * v + 0.6 * warp))
    fibres = cv2.resize(periodic_noise(rng, 64)[:, :8], (SIZE, SIZE), interpolation=cv2.INTER_LINEAR)
    return normalise(0.6 * rings + 0.4 * fibres, 0.9)


def tiles(rng: np.random.Generator, n: int = 4, grout: float = 0.06) -> np.ndarray:
    """n x n tiles with a per-tile brightness and dark grout lines."""
    u, v = grid_coords()
    iu, iv = np.floor(u * n).astype(int), np.floor(v * n).astype(int)
    shade = rng.uniform(-0.5, 0.5, (n, n))[iv, iu]
    fu, fv = u * n - iu, v * n - iv
    line = (np.minimum(fu, 1 - fu) < grout / 2) | (np.minimum(fv, 1 - fv) < grout / 2)
    t = 0.55 + 0.25 * shade + 0.08 * periodic_noise(rng, 32)
    return np.clip(np.where(line, 0.12, t), 0, 1).astype(np.float32)


def windows(rng: np.random.Generator, n: int = 4) -> np.ndarray:
    """Facade: n x n window cells; each a dark pane (some lit) on a light, slightly noisy wall."""
    u, v = grid_coords()
    iu, iv = np.floor(u * n).astype(int), np.floor(v * n).astype(int)
    fu, fv = u * n - iu, v * n - iv
    pane = (fu > 0.22) & (fu < 0.78) & (fv > 0.25) & (fv < 0.8)
    pane_val = np.where(rng.random((n, n)) < 0.15, 0.45, 0.05)[iv, iu] + 0.05 * rng.random((n, n))[iv, iu]
    wall = 0.7 + 0.06 * periodic_noise(rng, 16)
    return np.clip(np.where(pane, pane_val, wall), 0, 1).astype(np.float32)


def stripes(rng: np.random.Generator, n: int = 24) -> np.ndarray:
    """Vertical bands of random width and brightness (book spines, printed labels)."""
    widths = rng.uniform(0.5, 1.5, n)
    edges = np.concatenate([[0.0], np.cumsum(widths) / widths.sum()])
    u, _ = grid_coords()
    band = np.clip(np.searchsorted(edges, u, side="right") - 1, 0, n - 1)
    return np.clip(rng.uniform(0.1, 0.95, n)[band] + 0.03 * periodic_noise(rng, 32), 0, 1).astype(np.float32)


def planks(rng: np.random.Generator, rows: int = 4) -> np.ndarray:
    """Floor boards: rows along u with staggered seams, each board its own wood grain tone."""
    u, v = grid_coords()
    row = np.floor(v * rows).astype(int)
    shift = rng.uniform(0, 1, rows)[row]
    board_u = (u + shift) % 1.0
    board = row * 2 + (board_u > 0.5)
    tone = rng.uniform(-0.4, 0.4, 2 * rows)[board]
    fv = v * rows - row
    seam = (np.minimum(fv, 1 - fv) < 0.03) | (np.abs(board_u - 0.5) < 0.006) | (board_u < 0.006)
    return np.clip(np.where(seam, 0.1, 0.3 * (wood(rng) - 0.5) + 0.55 + 0.3 * tone), 0, 1).astype(np.float32)


def dash(rng: np.random.Generator) -> np.ndarray:
    """A checker of coarse blocks: cereal-box print, car-park paint, toys."""
    u, v = grid_coords()
    blocks = rng.uniform(0, 1, (6, 6))[np.floor(v * 6).astype(int), np.floor(u * 6).astype(int)]
    return normalise(blocks + 0.5 * periodic_noise(rng, 8), 1.0)


@lru_cache(maxsize=1)
def texture_bank() -> np.ndarray:
    """All textures and their blur pyramid: (len(NAMES), LEVELS, S, S) float32, same in every process."""
    rng = np.random.default_rng(20240607)
    u, v = grid_coords()
    base = [
        np.full((SIZE, SIZE), 0.5, np.float32),
        normalise(fractal(rng, 32, 3, 0.7), 0.9),
        normalise(fractal(rng, 3, 5, 0.55), 1.0),
        wood(rng),
        tiles(rng),
        normalise(np.sin(2 * np.pi * 48 * u) * np.sin(2 * np.pi * 48 * v) + 0.8 * fractal(rng, 16, 2), 0.8),
        windows(rng),
        stripes(rng),
        planks(rng),
        normalise(np.abs(fractal(rng, 12, 4, 0.6)) + 0.3 * periodic_noise(rng, 64), 1.0),
        dash(rng),
    ]
    assert len(base) == len(NAMES)
    bank = np.empty((len(base), LEVELS, SIZE, SIZE), np.float32)
    for i, tex in enumerate(base):
        for lvl in range(LEVELS):
            tiled = np.tile(tex, (3, 3))  # blur with wrap-around, so tiles stay seamless
            blurred = tiled if lvl == 0 else cv2.GaussianBlur(tiled, (0, 0), 2.0**lvl)
            bank[i, lvl] = blurred[SIZE : 2 * SIZE, SIZE : 2 * SIZE]
    return bank


@lru_cache(maxsize=1)
def sensor_noise_tile() -> np.ndarray:
    """Unit Gaussian noise (512, 512, 3) float32 read at a per-image offset (film grain / sensor noise)."""
    return np.random.default_rng(7).standard_normal((512, 512, 3)).astype(np.float32)

"""Depth maps for the auto-labeler: read them, or degrade the synthetic ones like a depth model.

Formats (docs/custom_data.md, "Depth maps for the auto-labeler"): a single-channel map of the
camera-frame z in metres, the size of its image, 0 (or non-finite) = no depth;
* `.png` 16-bit: metres = value / png_scale (the synthetic maps: 256, i.e. 3.9 mm steps);
* `.npy` float32 / float64 metres.
A depth model's output goes in a folder as `<image file stem>.png|.npy`, or an image record
names its map with `depth_path` (relative to the image root).

On the embedded default the auto-labeler reads the EXACT synthetic map and degrades it the way
a monocular depth foundation model errs (`degrade_depth`): smoothing across depth
discontinuities (foreground and background mix at object edges: "flying pixels"), spatially
correlated multiplicative noise, a depth-dependent bias (range compression/stretch) and a
per-image global scale bias (the dominant error of monocular metric depth). Every knob is in
params.yaml `autolabel.degrade`; each image's RNG is (seed, image id).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..config import DegradeConfig
from ..errors import DataError


def read_depth(path: str | Path, png_scale: float = 256.0, shape: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) float32 metres, 0 where unknown; DataError naming the file when unreadable or the
    size differs from `shape` (height, width)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "depth map not found")
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False).astype(np.float32)
        except (OSError, ValueError) as e:
            raise DataError(path, None, f"not a readable .npy depth map: {e}") from None
    else:
        q = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if q is None or q.ndim != 2 or q.dtype != np.uint16:
            raise DataError(path, None, "a PNG depth map must be single-channel 16-bit")
        d = q.astype(np.float32) / np.float32(png_scale)
    if d.ndim != 2:
        raise DataError(path, None, f"depth map must be 2-D (H, W), got shape {d.shape}")
    if shape is not None and d.shape != tuple(shape):
        raise DataError(path, None, f"depth map is {d.shape[1]}x{d.shape[0]}, its image is {shape[1]}x{shape[0]}")
    return np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)


def depth_path_of(image: dict, image_root: Path, depth_dir: str) -> Path:
    """The image's depth map: <depth_dir>/<stem>.npy|.png when depth_dir is set, else its depth_path."""
    if depth_dir:
        stem = Path(image["file_path"]).stem
        for ext in (".npy", ".png"):
            p = Path(depth_dir) / f"{stem}{ext}"
            if p.is_file():
                return p
        return Path(depth_dir) / f"{stem}.png"
    if not image.get("depth_path"):
        raise DataError(
            image.get("file_path", "?"),
            f"image {image.get('id')}",
            "no depth_path in the image record and no autolabel.depth_dir given",
        )
    return image_root / image["depth_path"]


def edge_mask(depth: np.ndarray, threshold: float, width: int) -> np.ndarray:
    """Pixels within width/2 of a relative depth jump > threshold to a 4-neighbour (H, W) bool."""
    logd = np.log(np.maximum(depth, 1e-3))
    jump = np.zeros(depth.shape, dtype=bool)
    t = np.log1p(threshold)
    dx = np.abs(np.diff(logd, axis=1)) > t  # (H, W-1)
    dy = np.abs(np.diff(logd, axis=0)) > t  # (H-1, W)
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    jump[1:] |= dy
    jump[:-1] |= dy
    k = max(1, width // 2) * 2 + 1
    return cv2.dilate(jump.astype(np.uint8), np.ones((k, k), np.uint8)) > 0


def smooth_field(shape: tuple[int, int], rng: np.random.Generator, px: int) -> np.ndarray:
    """Unit-variance noise correlated over ~px pixels: a coarse Gaussian grid (one value per px
    pixels) upsampled bicubically, rescaled to standard deviation 1."""
    h, w = shape
    coarse = rng.standard_normal((max(2, h // max(px, 1) + 1), max(2, w // max(px, 1) + 1))).astype(np.float32)
    n = (
        cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        if px > 1
        else rng.standard_normal(shape).astype(np.float32)
    )
    return n / max(float(n.std()), 1e-6)


def degrade_depth(depth: np.ndarray, rng: np.random.Generator, cfg: DegradeConfig) -> tuple[np.ndarray, float]:
    """A depth-model-like copy of an exact map (H, W); returns it and the image's global scale."""
    valid = depth > 0
    d = depth.astype(np.float32).copy()
    k = cfg.edge_blur_px
    if k > 1:
        w = valid.astype(np.float32)
        mean = cv2.blur(d * w, (k, k)) / np.maximum(cv2.blur(w, (k, k)), 1e-6)
        d = np.where(edge_mask(depth, cfg.edge_threshold, k) & valid, mean, d)
    if cfg.noise_rel > 0:
        d = d * (1.0 + cfg.noise_rel * smooth_field(d.shape, rng, cfg.noise_px))
    if cfg.far_bias:
        d = d * (1.0 + cfg.far_bias * np.log(np.maximum(d, 1e-3) / cfg.ref_depth))
    scale = float(np.exp(rng.normal(0.0, cfg.scale_sigma))) if cfg.scale_sigma > 0 else 1.0
    d = np.where(valid, np.maximum(d * scale, 1e-3), 0.0).astype(np.float32)
    return d, scale


def image_rng(seed: int, image_id: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed) % 2**63, int(image_id) % 2**63]))


__all__ = ["degrade_depth", "depth_path_of", "edge_mask", "image_rng", "read_depth", "smooth_field"]

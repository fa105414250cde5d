"""The small monocular 3D detector: a CNN on the object's crop + geometric features + a category
embedding -> depth, dimensions, rotation and the 3D centre (refineany3d.detector.encoding).

    crop (S x S RGB) -> 4 stride-2 conv stages -> 1x1 conv -> flatten        (appearance)
    geometric features (10: box position / size / focal, border flags) -> MLP  (geometry)
    category index -> embedding (an extra 'unknown' row for unseen classes)
    concat -> 2 fully connected layers -> heads:
        depth (mu, log b)  Laplace mean and log-scale of t_depth (log focal-normalised depth)
        dims (3)           log-ratio to the category's prior dims
        rot (2)            sin 2 alpha, cos 2 alpha of the allocentric yaw
        down (3)           the object's down axis in the camera frame (normalised on decode)
        offset (2)         projected 3D centre - 2D box centre, in box units

The detector is deliberately small (it trains on 2 CPU cores in minutes), so its errors are
real and coupled: depth, dims, orientation and position all err together, the regime the
refinement has to cope with. Its confidence is exp(-b): objects with an uncertain depth rank
lower (a Laplace-uncertainty score, as in MonoFlex / GUPNet), times the 2D box's score.

Checkpoint (`detector.pt`): {format, arch, priors, state_dict, ...}, `torch.load(weights_only=True)`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .data import N_GEOM
from .encoding import Priors

CHECKPOINT_FORMAT = "refineany3d-mono3d-detector-1"
MEAN, STD = 0.45, 0.25
HEAD_CHANNELS = 16
OUTPUTS = {"depth": 1, "log_b": 1, "dims": 3, "rot": 2, "down": 3, "offset": 2}


@dataclass(frozen=True)
class DetectorArch:
    crop_size: int = 64
    width: tuple[int, ...] = (16, 32, 64, 96)
    embed_dim: int = 16
    hidden: int = 192
    n_categories: int = 1  # known categories; the embedding has one more row (unknown)

    def to_dict(self) -> dict:
        return {**asdict(self), "width": list(self.width)}

    @classmethod
    def from_dict(cls, d: dict) -> DetectorArch:
        return cls(
            int(d["crop_size"]),
            tuple(int(w) for w in d["width"]),
            int(d["embed_dim"]),
            int(d["hidden"]),
            int(d["n_categories"]),
        )


def conv_bn_relu(c_in: int, c_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class Mono3DNet(nn.Module):
    """(crop (B, 3, S, S) in [0, 1], geometric features (B, 10), category index (B,)) -> (B, 12)."""

    def __init__(self, arch: DetectorArch):
        super().__init__()
        self.arch = arch
        a, b, c, d = arch.width
        self.features = nn.Sequential(
            conv_bn_relu(3, a, 2),
            conv_bn_relu(a, b, 2),
            conv_bn_relu(b, b, 1),
            conv_bn_relu(b, c, 2),
            conv_bn_relu(c, c, 1),
            conv_bn_relu(c, d, 2),
            conv_bn_relu(d, d, 1),
            nn.Conv2d(d, HEAD_CHANNELS, 1),
            nn.ReLU(inplace=True),
            nn.Flatten(),
        )
        cells = (arch.crop_size // 16) ** 2
        self.geom = nn.Sequential(nn.Linear(N_GEOM, 64), nn.ReLU(inplace=True))
        self.embed = nn.Embedding(arch.n_categories + 1, arch.embed_dim)
        width = HEAD_CHANNELS * cells + 64 + arch.embed_dim
        self.trunk = nn.Sequential(
            nn.Linear(width, arch.hidden),
            nn.ReLU(inplace=True),
            nn.Linear(arch.hidden, arch.hidden),
            nn.ReLU(inplace=True),
        )
        self.head = nn.Linear(arch.hidden + N_GEOM + arch.embed_dim, sum(OUTPUTS.values()))

    def forward(self, crop: torch.Tensor, geom: torch.Tensor, cat: torch.Tensor) -> torch.Tensor:
        e = self.embed(cat)
        h = torch.cat([self.features((crop - MEAN) / STD), self.geom(geom), e], dim=1)
        return self.head(torch.cat([self.trunk(h), geom, e], dim=1))


def split_outputs(y: torch.Tensor | np.ndarray) -> dict:
    """(B, 12) -> named slices (depth and log_b as (B,))."""
    out, k = {}, 0
    for name, n in OUTPUTS.items():
        out[name] = y[:, k] if n == 1 else y[:, k : k + n]
        k += n
    return out


def to_input(crops: np.ndarray) -> torch.Tensor:
    """(B, S, S, 3) uint8 -> (B, 3, S, S) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(crops.transpose(0, 3, 1, 2), dtype=np.float32) / 255.0)


def save_detector(model: Mono3DNet, priors: Priors, path: str | Path, extra: dict | None = None) -> Path:
    import io

    from ..io.atomic import atomic_write_bytes

    buf = io.BytesIO()
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "arch": model.arch.to_dict(),
            "priors": priors.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            **(extra or {}),
        },
        buf,
    )
    return atomic_write_bytes(path, buf.getvalue())


def load_detector(path: str | Path) -> tuple[Mono3DNet, Priors, dict]:
    """(model in eval mode, priors, checkpoint dict) from detector.pt or its run folder."""
    from ..errors import DataError

    p = Path(path)
    p = p / "detector.pt" if p.is_dir() else p
    if not p.is_file():
        raise DataError(p, None, "detector checkpoint not found (run the detect stage)")
    ckpt = torch.load(p, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise DataError(p, None, f"not a detector checkpoint (format {CHECKPOINT_FORMAT!r} expected)")
    model = Mono3DNet(DetectorArch.from_dict(ckpt["arch"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval(), Priors.from_dict(ckpt["priors"]), ckpt


__all__ = [
    "CHECKPOINT_FORMAT",
    "DetectorArch",
    "Mono3DNet",
    "OUTPUTS",
    "load_detector",
    "save_detector",
    "split_outputs",
    "to_input",
]

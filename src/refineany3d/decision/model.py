"""The small CNN decision model: the CPU stand-in for the VLM.

This is the paper's "lightweight discriminative action classifier" (App. A.2): it sees the same
rendered sample the VLM sees (the object's fixed 336x336 crop with the current box's green
wireframe, `refineany3d.render.render_sample`), downscaled to `input_size` px, and predicts the
same two tokens with two heads: direction (closer / ok / farther) and magnitude (small / medium /
large; read only when the direction is not ok). It is a STAND-IN: the real decision model of the
method is the VLM (refineany3d.vlm); this one exists so the whole pipeline runs on two CPU cores.

Architecture: a stem (default a 4x4 stride-4 "patchify" conv, so no full-resolution feature map
has to be trained on a 2-core CPU) and stride-2 stages of two 3x3 conv-BN-ReLU each, down to an
(S/16) x (S/16) map, a 1x1 conv to 32 channels, then the spatial map is FLATTENED (not pooled: the task is where the
wireframe's edges lie relative to the object's and the crop frame) into a shared hidden layer
and the two linear heads; the hidden layer also gets the global max and mean of the last map
(extremes: where the wireframe's outermost edges are), and the input gets two constant
coordinate channels (CoordConv), so positions relative to the crop frame are easy to read. A
third, training-only head regresses the shift ratio r (denser
supervision of "how far off" than the three magnitude buckets); it is not part of the exported
graph and never decides. Input normalisation lives inside the module, so the ONNX graph takes
float32 RGB in [0, 1], (B, 3, S, S).

With `context` > 0 (the camera-aware variant, issue 12 item 5; refineany3d.decision.context) the
module also takes a (B, C) context vector: its first four numbers (the crop centre's viewing ray
and the crop's half-span in ray units) become two more input channels, the ray direction of every
pixel (ray + span x the CoordConv grid: CAM-Convs' f-normalised ray channels), and the whole vector,
batch-normalised, joins the hidden layer through a small linear layer.

A checkpoint (`decision.pt`) is a plain dict {format, arch, state_dict, ...}, loadable with
`torch.load(weights_only=True)`; `load_model(path)` rebuilds the module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..actions import Action
from .codec import DIRECTIONS, MAGNITUDES, decode, preprocess  # noqa: F401 - torch-free, re-exported here

CHECKPOINT_FORMAT = "refineany3d-decision-cnn-1"
STAND_IN_NOTE = (
    "small CNN decision model: the paper's lightweight discriminative action classifier, "
    "the CPU stand-in for the VLM (same rendered input, same action tokens)"
)
MEAN = (0.45, 0.45, 0.45)
STD = (0.25, 0.25, 0.25)
HEAD_CHANNELS = 32


@dataclass(frozen=True)
class Arch:
    """What a checkpoint needs to rebuild its module."""

    input_size: int = 128
    width: tuple[int, ...] = (32, 48, 96)
    hidden: int = 128
    patch: int = 4  # stem: a patch x patch conv with stride patch (4: patchify; 2: a 3x3 stride-2 conv)
    coords: bool = True  # two constant input channels: the pixel's x and y in [-1, 1] (CoordConv)
    global_pool: bool = True  # also feed the global max and mean of the last conv map to the hidden layer
    context: int = 0  # camera-aware context features (refineany3d.decision.context); 0 = image only

    def __post_init__(self) -> None:
        if self.patch not in (2, 4) or len(self.width) < 2 or self.input_size % self.downsample:
            raise ValueError(
                f"invalid decision CNN {self}: patch must be 2 or 4, width >= 2 stages, "
                f"input_size a multiple of {self.downsample}"
            )

    @property
    def downsample(self) -> int:
        """Input pixels per cell of the final map: the stem's stride x 2 per further stage."""
        return self.patch * 2 ** (len(self.width) - 1)

    @property
    def cells(self) -> int:
        return (self.input_size // self.downsample) ** 2

    def to_dict(self) -> dict:
        return {**asdict(self), "width": list(self.width)}

    @classmethod
    def from_dict(cls, d: dict) -> Arch:
        return cls(
            int(d["input_size"]),
            tuple(int(w) for w in d["width"]),
            int(d["hidden"]),
            int(d.get("patch", 2)),
            bool(d.get("coords", False)),
            bool(d.get("global_pool", False)),
            int(d.get("context", 0)),
        )

    @property
    def in_channels(self) -> int:
        """RGB, + x / y coordinates (coords), + x / y ray directions (context)."""
        return 3 + (2 if self.coords else 0) + (2 if self.context else 0)


def conv_bn_relu(c_in: int, c_out: int, stride: int, kernel: int = 3) -> nn.Sequential:
    pad = 1 if kernel == 3 else 0
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride, pad, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True)
    )


def stem(arch: Arch) -> nn.Sequential:
    """patch 4: a 4x4 stride-4 'patchify' conv (no full-resolution maps: cheap to train on a CPU);
    patch 2: a 3x3 stride-2 conv."""
    return conv_bn_relu(arch.in_channels, arch.width[0], arch.patch, 4 if arch.patch == 4 else 3)


CONTEXT_HIDDEN = 32


class DecisionCNN(nn.Module):
    """(B, 3, S, S) float RGB in [0, 1] [, (B, C) context] -> (direction logits (B, 3), magnitude logits (B, 3))."""

    def __init__(self, arch: Arch = Arch()):
        super().__init__()
        self.arch = arch
        layers = [stem(arch)]
        for c_in, c_out in zip(arch.width, arch.width[1:]):
            layers += [conv_bn_relu(c_in, c_out, 2), conv_bn_relu(c_out, c_out, 1)]
        self.features = nn.Sequential(*layers)
        self.reduce = nn.Sequential(nn.Conv2d(arch.width[-1], HEAD_CHANNELS, 1), nn.ReLU(inplace=True), nn.Flatten())
        n_in = HEAD_CHANNELS * arch.cells + (2 * arch.width[-1] if arch.global_pool else 0)
        if arch.context:
            self.context = nn.Sequential(
                nn.BatchNorm1d(arch.context), nn.Linear(arch.context, CONTEXT_HIDDEN), nn.ReLU(inplace=True)
            )
            n_in += CONTEXT_HIDDEN
        self.hidden = nn.Sequential(nn.Linear(n_in, arch.hidden), nn.ReLU(inplace=True), nn.Dropout(0.1))
        self.direction = nn.Linear(arch.hidden, 3)
        self.magnitude = nn.Linear(arch.hidden, 3)
        self.ratio = nn.Linear(arch.hidden, 1)  # training-only auxiliary head: regresses r (not exported)
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1))
        side = torch.linspace(-1.0, 1.0, arch.input_size)
        grid = torch.stack([side.view(1, -1).expand(arch.input_size, -1), side.view(-1, 1).expand(-1, arch.input_size)])
        self.register_buffer("grid", grid.unsqueeze(0).contiguous(), persistent=False)  # (1, 2, S, S): x, y

    def embed(self, x: torch.Tensor, ctx: torch.Tensor | None = None) -> torch.Tensor:
        x = (x - self.mean) / self.std
        if self.arch.coords:
            x = torch.cat([x, self.grid.expand(x.shape[0], -1, -1, -1)], dim=1)  # (B, 5, S, S)
        if self.arch.context:
            if ctx is None or ctx.shape[-1] != self.arch.context:
                raise ValueError(f"this decision CNN needs a (B, {self.arch.context}) context input")
            rays = ctx[:, 0:2, None, None] + ctx[:, 2:4, None, None] * self.grid  # (B, 2, S, S)
            x = torch.cat([x, rays], dim=1)  # (B, 7, S, S)
        f = self.features(x)  # (B, C, S/16, S/16)
        parts = [self.reduce(f)]
        if self.arch.global_pool:
            parts += [f.amax(dim=(2, 3)), f.mean(dim=(2, 3))]
        if self.arch.context:
            parts.append(self.context(ctx))  # (B, CONTEXT_HIDDEN)
        return self.hidden(torch.cat(parts, dim=1))  # (B, hidden)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.embed(x, ctx)
        return self.direction(h), self.magnitude(h)

    def forward_train(
        self, x: torch.Tensor, ctx: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The two heads plus the auxiliary shift-ratio regression (B,)."""
        h = self.embed(x, ctx)
        return self.direction(h), self.magnitude(h), self.ratio(h)[:, 0]


def action_targets(actions: Sequence[Action]) -> tuple[np.ndarray, np.ndarray]:
    """Head targets of actions: direction index (B,) in 0..2, magnitude index (B,) in 0..2 or -1 (ok)."""
    d = np.array([int(a.direction) + 1 for a in actions], dtype=np.int64)
    m = np.array([int(a.magnitude) for a in actions], dtype=np.int64)
    return d, m


def save_checkpoint(model: DecisionCNN, path: str | Path, extra: dict | None = None) -> Path:
    """Write {format, arch, state_dict, **extra} atomically (temp + rename)."""
    import io

    from ..io.atomic import atomic_write_bytes

    buf = io.BytesIO()
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "arch": model.arch.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            **(extra or {}),
        },
        buf,
    )
    return atomic_write_bytes(path, buf.getvalue())


def resolve_checkpoint(path: str | Path) -> Path:
    """A .pt file, or a run folder holding decision.pt."""
    p = Path(path)
    return p / "decision.pt" if p.is_dir() else p


def load_model(path: str | Path) -> tuple[DecisionCNN, dict]:
    """Rebuild the module (eval mode) from a checkpoint; returns (model, checkpoint dict)."""
    from ..errors import DataError

    p = resolve_checkpoint(path)
    if not p.is_file():
        raise DataError(p, None, "decision model checkpoint not found")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - UnpicklingError, RuntimeError (not a zip), EOFError, ...
        raise DataError(
            p,
            None,
            f"not a readable torch checkpoint ({type(e).__name__}: "
            f"{str(e).strip().splitlines()[0][:160] if str(e).strip() else 'no detail'})",
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise DataError(p, None, f"not a decision model checkpoint (format {CHECKPOINT_FORMAT!r} expected)")
    try:
        model = DecisionCNN(Arch.from_dict(ckpt["arch"]))
        model.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise DataError(p, None, f"decision model checkpoint does not match its architecture: {e}") from None
    return model.eval(), ckpt


def count_macs(arch: Arch) -> int:
    """Multiply-accumulates of one forward pass (convs + linears), for the docs and run.json."""
    k = 16 if arch.patch == 4 else 9
    side = arch.input_size // arch.patch
    macs = arch.in_channels * arch.width[0] * k * side * side
    for c_in, c_out in zip(arch.width, arch.width[1:]):
        side //= 2
        macs += (c_in + c_out) * c_out * 9 * side * side
    n_in = HEAD_CHANNELS * arch.cells + (2 * arch.width[-1] if arch.global_pool else 0)
    if arch.context:
        macs += arch.context * CONTEXT_HIDDEN
        n_in += CONTEXT_HIDDEN
    macs += arch.width[-1] * HEAD_CHANNELS * arch.cells + n_in * arch.hidden + arch.hidden * 6
    return int(macs)


__all__ = [
    "Arch",
    "CHECKPOINT_FORMAT",
    "DecisionCNN",
    "STAND_IN_NOTE",
    "action_targets",
    "count_macs",
    "decode",
    "load_model",
    "preprocess",
    "resolve_checkpoint",
    "save_checkpoint",
]

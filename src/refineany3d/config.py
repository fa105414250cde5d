"""Pipeline configuration as grouped dataclasses; params.yaml is their serialised form.

Each section of params.yaml maps to one dataclass below, validated in __post_init__. An
unknown key is an error (a typo must not silently fall back to a default). Load with
`Params.from_yaml("params.yaml")`; tests check every `params:` key in dvc.yaml exists here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import yaml

from .io.kitti import CAM_OFFSETS


@dataclass
class KittiConfig:
    """Real KITTI-layout folders converted to Omni3D JSON (stage `convert_kitti`)."""

    roots: dict[str, str] = field(default_factory=dict)
    """name -> KITTI root (ROOT/<split>/{image_2,label_2,calib}); relative to the repo or absolute."""
    results: dict[str, str] = field(default_factory=dict)
    """name -> a KITTI result folder (NNNNNN.txt with scores) drawn as predictions on that root."""
    split: str = "training"
    """Sub-folder of each root that holds image_2 / label_2 / calib."""
    cam_offset: str = "p2"
    """Camera-2 offset added to KITTI locations: p2 = K^-1 P2[:, 3], none = 0 (docs/coordinates.md)."""

    def __post_init__(self) -> None:
        if self.cam_offset not in CAM_OFFSETS:
            raise ValueError(f"kitti.cam_offset must be one of {CAM_OFFSETS}, got {self.cam_offset!r}")
        if not self.split:
            raise ValueError("kitti.split must not be empty")
        unknown = set(self.results) - set(self.roots)
        if unknown:
            raise ValueError(f"kitti.results names {sorted(unknown)} that are not in kitti.roots")


@dataclass
class VizConfig:
    """Wireframe pictures (stage `viz_kitti`)."""

    min_score: float = 0.0
    """Predictions below this score are not drawn."""
    max_images: int = 0
    """Draw at most this many images per dataset (0 = all)."""

    def __post_init__(self) -> None:
        if self.max_images < 0:
            raise ValueError(f"viz.max_images must be >= 0, got {self.max_images}")


@dataclass
class Params:
    """All sections of params.yaml."""

    kitti: KittiConfig = field(default_factory=KittiConfig)
    viz: VizConfig = field(default_factory=VizConfig)

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> "Params":
        return build_dataclass(cls, raw, "params")

    @classmethod
    def from_yaml(cls, path: str | Path = "params.yaml") -> "Params":
        return cls.from_dict(yaml.safe_load(Path(path).read_text()) or {})


def build_dataclass(cls: type, raw: dict[str, Any], where: str) -> Any:
    """Instantiate cls from a nested dict, recursing into dataclass fields; unknown keys raise."""
    if not isinstance(raw, dict):
        raise ValueError(f"{where} must be a mapping, got {type(raw).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = set(raw) - set(known)
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)} (known: {sorted(known)})")
    kwargs = {}
    for name, value in raw.items():
        ftype = known[name].type
        sub = globals().get(ftype) if isinstance(ftype, str) else ftype
        kwargs[name] = build_dataclass(sub, value, f"{where}.{name}") if is_dataclass(sub) else value
    return cls(**kwargs)

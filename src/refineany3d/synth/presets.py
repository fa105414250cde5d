"""Dataset presets (`refineany3d synth --preset NAME`) and the split plan they imply.

A preset fixes the image size, how many scenes each sub-dataset gets (split into train / val /
test by `fractions`), the novel-camera scales and how many test scenes are re-rendered at each
scale. `--images N` replaces the per-sub-dataset scene count and keeps the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import RefineAny3DError

SPLITS = ("train", "val", "test")
SPLIT_CODE = {"train": 0, "val": 1, "test": 2}
MAX_SCALES = 7  # dataset ids 100 r + 3 .. 100 r + 9 are the novel-camera files
MAX_IMAGES = 999_999  # image id = dataset_id * 1e6 + index


class SynthError(RefineAny3DError, ValueError):
    """Bad synth input: unknown preset or regime, negative counts, unwritable output."""


@dataclass(frozen=True)
class Preset:
    name: str
    width: int
    height: int
    images: int  # scenes per sub-dataset, all splits together
    fractions: tuple[float, float, float] = (0.7, 0.1, 0.2)
    novel_camera_scales: tuple[float, ...] = (0.5, 0.75, 1.5)
    novel_camera_images: int = 0  # per sub-dataset and scale: the first N test scenes
    image_format: str = "jpg"
    jpeg_quality: int = 92

    def __post_init__(self) -> None:
        if self.images < 0 or self.novel_camera_images < 0:
            raise SynthError(
                f"image counts must be >= 0, got images={self.images}, "
                f"novel_camera_images={self.novel_camera_images}"
            )
        if self.images > MAX_IMAGES:
            raise SynthError(f"at most {MAX_IMAGES} images per sub-dataset, got {self.images}")
        if self.width < 16 or self.height < 16:
            raise SynthError(f"image size must be at least 16 x 16, got {self.width} x {self.height}")
        if len(self.fractions) != 3 or min(self.fractions) < 0 or abs(sum(self.fractions) - 1) > 1e-6:
            raise SynthError(f"fractions (train, val, test) must be >= 0 and sum to 1, got {self.fractions}")
        if len(self.novel_camera_scales) > MAX_SCALES or any(s <= 0 for s in self.novel_camera_scales):
            raise SynthError(f"at most {MAX_SCALES} positive novel-camera scales, got {self.novel_camera_scales}")
        if self.image_format not in ("jpg", "png"):
            raise SynthError(f"image_format must be jpg or png, got {self.image_format!r}")

    def split_sizes(self) -> dict[str, int]:
        """Scenes per split: train and val rounded from the fractions, test takes the rest."""
        n_train = int(round(self.fractions[0] * self.images))
        n_val = min(int(round(self.fractions[1] * self.images)), self.images - n_train)
        return {"train": n_train, "val": n_val, "test": self.images - n_train - n_val}

    def novel_camera_count(self) -> int:
        return min(self.novel_camera_images, self.split_sizes()["test"])


PRESETS: dict[str, Preset] = {
    "tiny": Preset("tiny", 160, 120, 12, novel_camera_images=2),
    "demo": Preset("demo", 640, 480, 900, novel_camera_images=60),
    "full": Preset("full", 640, 480, 10000, novel_camera_images=1000),
}


def resolve_preset(name: str, images: int | None = None, **overrides) -> Preset:
    """The named preset, with the scene count (and any other field) replaced when given."""
    if name not in PRESETS:
        raise SynthError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
    if images is not None:
        overrides["images"] = int(images)
    try:
        return replace(PRESETS[name], **overrides)
    except TypeError as e:
        raise SynthError(f"bad preset override: {e}") from None


def scale_tag(s: float) -> str:
    """Split name suffix of a novel-camera scale: 0.5 -> 'cam0.5', 1.5 -> 'cam1.5'."""
    return f"cam{s:g}"

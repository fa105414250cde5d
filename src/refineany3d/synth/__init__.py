"""Embedded default dataset: procedural, rasterised, Omni3D-format synthetic scenes.

Three sub-datasets mimic Omni3D's regimes: street (KITTI / nuScenes-like), room (SUN RGB-D /
ARKitScenes-like) and tabletop (Objectron-like). Objects are composites of primitives with
real-world size priors, rendered by a numba z-buffer rasteriser with Lambertian shading; every
annotation field is measured on the render. Run `refineany3d synth --out ROOT`; see
docs/synthetic.md for the layout, splits, categories and field definitions.

    from refineany3d.synth import generate, resolve_preset
    generate("data/omni3d", resolve_preset("demo"), seed=0, workers=2)
"""

from .catalog import CATALOG, REGIMES, base_names, novel_names
from .layout import sample_scene
from .presets import PRESETS, Preset, SynthError, resolve_preset
from .writer import DEPTH_SCALE, NAMES, decode_depth, generate

__all__ = [
    "CATALOG",
    "DEPTH_SCALE",
    "NAMES",
    "PRESETS",
    "REGIMES",
    "Preset",
    "SynthError",
    "base_names",
    "decode_depth",
    "generate",
    "novel_names",
    "resolve_preset",
    "sample_scene",
]

"""The synthetic categories: Omni3D name, regime, real-world size prior, composite builder, placement.

Size priors are (mean, std) of the target size (l, h, w) in metres: l along the object's front
(local +x, the heading; for furniture the side a person uses), h up, w to the side. Omni3D's
`dimensions` are [w, h, l]. A sample draws one shared and one per-axis normal deviate
(dim = mean + std (0.6 z_shared + 0.8 z_axis), clipped to +-2.5 std and >= 0.3 mean), so big
objects tend to be big on every axis. The annotated box is the tight extent of the built
composite, which is within millimetres of the target.

Novel categories (never in train, only in val/test; OVMono3D-style) are marked `novel`.
`rigid` marks objects that are not articulated people; `boxy` marks rigid objects whose shape
fills their cuboid (vehicles, furniture, cartons, laptops, keyboards, phones), for which
IoU(bbox2D_tight, bbox2D_proj) > 0.7 is expected when unoccluded, as in real data; round, wiry
and articulated objects (bottles, bicycles, people) are where the tight box departs most from
the projected cuboid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..categories import NAME_TO_ID
from . import composites_room as room
from . import composites_street as street
from . import composites_tabletop as table
from .materials import Materials
from .mesh import Mesh, MeshBuilder, tight_extent

REGIMES = ("street", "room", "tabletop")

# placement modes: lane (vehicles on the road), walk (sidewalk or crossing), edge (road edge),
# wall (furniture against a wall), free (anywhere on the floor), support (on top of a support
# object), table (on the table top).


@dataclass(frozen=True)
class CategorySpec:
    name: str
    regime: str
    mean_lhw: tuple[float, float, float]
    std_lhw: tuple[float, float, float]
    build: Callable
    weight: float
    placement: str
    novel: bool = False
    rigid: bool = True
    boxy: bool = False
    support: bool = False
    max_tilt_deg: float = 0.0

    @property
    def category_id(self) -> int:
        return NAME_TO_ID[self.name]


def spec(name, regime, mean, std, build, weight, placement, **kw) -> CategorySpec:
    return CategorySpec(name, regime, tuple(mean), tuple(std), build, weight, placement, **kw)


CATALOG: tuple[CategorySpec, ...] = (
    # street (KITTI / nuScenes-like)
    spec(
        "car",
        "street",
        (3.9, 1.52, 1.62),
        (0.35, 0.1, 0.08),
        street.build_car,
        0.34,
        "lane",
        max_tilt_deg=1.5,
        boxy=True,
    ),
    spec(
        "van", "street", (5.0, 2.1, 1.95), (0.4, 0.18, 0.1), street.build_van, 0.06, "lane", max_tilt_deg=1.0, boxy=True
    ),
    spec(
        "truck",
        "street",
        (8.5, 3.2, 2.5),
        (1.5, 0.3, 0.12),
        street.build_truck,
        0.05,
        "lane",
        max_tilt_deg=1.0,
        boxy=True,
    ),
    spec(
        "bus",
        "street",
        (11.0, 3.2, 2.55),
        (1.2, 0.15, 0.08),
        street.build_bus,
        0.03,
        "lane",
        max_tilt_deg=0.5,
        boxy=True,
    ),
    spec("trailer", "street", (8.0, 3.2, 2.5), (1.8, 0.3, 0.1), street.build_trailer, 0.02, "lane", boxy=True),
    spec(
        "pedestrian", "street", (0.7, 1.72, 0.6), (0.15, 0.09, 0.06), street.build_pedestrian, 0.16, "walk", rigid=False
    ),
    spec("cyclist", "street", (1.75, 1.72, 0.62), (0.1, 0.08, 0.05), street.build_cyclist, 0.06, "edge", rigid=False),
    spec("motorcycle", "street", (2.0, 1.1, 0.8), (0.15, 0.08, 0.08), street.build_motorcycle, 0.03, "edge"),
    spec("bicycle", "street", (1.72, 1.05, 0.6), (0.08, 0.06, 0.05), street.build_bicycle, 0.03, "edge"),
    spec("traffic cone", "street", (0.42, 0.75, 0.42), (0.06, 0.15, 0.06), street.build_traffic_cone, 0.07, "edge"),
    spec("barrier", "street", (2.0, 1.0, 0.55), (0.4, 0.1, 0.08), street.build_barrier, 0.05, "edge", boxy=True),
    spec("tram", "street", (15.0, 3.4, 2.6), (2.0, 0.1, 0.05), street.build_tram, 0.05, "lane", novel=True, boxy=True),
    spec("cart", "street", (0.95, 1.0, 0.55), (0.08, 0.05, 0.04), street.build_cart, 0.05, "walk", novel=True),
    # room (SUN RGB-D / ARKitScenes-like)
    spec("chair", "room", (0.52, 0.9, 0.5), (0.05, 0.08, 0.05), room.build_chair, 0.18, "free", boxy=True),
    spec("table", "room", (0.85, 0.74, 1.35), (0.2, 0.04, 0.3), room.build_table, 0.1, "free", support=True, boxy=True),
    spec("desk", "room", (0.7, 0.75, 1.3), (0.08, 0.03, 0.2), room.build_desk, 0.07, "wall", support=True, boxy=True),
    spec("sofa", "room", (0.9, 0.85, 2.0), (0.08, 0.06, 0.3), room.build_sofa, 0.07, "wall", boxy=True),
    spec("bed", "room", (2.05, 1.0, 1.5), (0.08, 0.12, 0.25), room.build_bed, 0.05, "wall", boxy=True),
    spec(
        "cabinet", "room", (0.5, 0.9, 0.8), (0.08, 0.25, 0.2), room.build_cabinet, 0.1, "wall", support=True, boxy=True
    ),
    spec(
        "night stand",
        "room",
        (0.42, 0.55, 0.45),
        (0.04, 0.05, 0.05),
        room.build_night_stand,
        0.05,
        "wall",
        support=True,
        boxy=True,
    ),
    spec("bookcase", "room", (0.33, 1.8, 0.9), (0.04, 0.25, 0.2), room.build_bookcase, 0.06, "wall", boxy=True),
    spec("lamp", "room", (0.4, 1.55, 0.4), (0.06, 0.15, 0.06), room.build_lamp, 0.05, "free"),
    spec("box", "room", (0.5, 0.35, 0.4), (0.15, 0.12, 0.12), room.build_box, 0.08, "free", boxy=True),
    spec("bin", "room", (0.3, 0.42, 0.3), (0.05, 0.06, 0.05), room.build_bin, 0.05, "free"),
    spec(
        "television", "room", (0.22, 0.65, 1.05), (0.03, 0.12, 0.2), room.build_television, 0.06, "support", boxy=True
    ),
    spec(
        "monitor",
        "room",
        (0.2, 0.45, 0.55),
        (0.03, 0.05, 0.08),
        room.build_monitor,
        0.07,
        "support",
        novel=True,
        boxy=True,
    ),
    spec(
        "dresser",
        "room",
        (0.5, 0.95, 1.2),
        (0.05, 0.12, 0.2),
        room.build_dresser,
        0.06,
        "wall",
        novel=True,
        support=True,
        boxy=True,
    ),
    spec(
        "potted plant", "room", (0.45, 0.8, 0.45), (0.1, 0.25, 0.1), room.build_potted_plant, 0.06, "free", novel=True
    ),
    # tabletop (Objectron-like)
    spec("cup", "tabletop", (0.115, 0.1, 0.085), (0.01, 0.015, 0.01), table.build_cup, 0.15, "table"),
    spec("bottle", "tabletop", (0.075, 0.25, 0.075), (0.01, 0.04, 0.01), table.build_bottle, 0.14, "table"),
    spec("laptop", "tabletop", (0.24, 0.22, 0.33), (0.02, 0.02, 0.03), table.build_laptop, 0.12, "table", boxy=True),
    spec(
        "books", "tabletop", (0.23, 0.06, 0.16), (0.03, 0.03, 0.02), table.build_books, 0.13, "table", max_tilt_deg=2.0
    ),
    spec("shoes", "tabletop", (0.28, 0.11, 0.1), (0.03, 0.015, 0.01), table.build_shoes, 0.12, "table"),
    spec("camera", "tabletop", (0.14, 0.1, 0.13), (0.015, 0.01, 0.012), table.build_camera, 0.1, "table"),
    spec(
        "cereal box", "tabletop", (0.07, 0.3, 0.2), (0.01, 0.03, 0.02), table.build_cereal_box, 0.12, "table", boxy=True
    ),
    spec("bowl", "tabletop", (0.16, 0.07, 0.16), (0.03, 0.015, 0.03), table.build_bowl, 0.1, "table"),
    spec(
        "keyboard",
        "tabletop",
        (0.14, 0.03, 0.44),
        (0.015, 0.004, 0.03),
        table.build_keyboard,
        0.1,
        "table",
        novel=True,
        boxy=True,
    ),
    spec(
        "phone",
        "tabletop",
        (0.15, 0.009, 0.075),
        (0.01, 0.001, 0.005),
        table.build_phone,
        0.1,
        "table",
        novel=True,
        boxy=True,
    ),
)

BY_NAME: dict[str, CategorySpec] = {c.name: c for c in CATALOG}


def regime_specs(regime: str, allow_novel: bool) -> list[CategorySpec]:
    """The categories that may appear in a scene of this regime (novel ones only if allowed)."""
    if regime not in REGIMES:
        raise ValueError(f"unknown regime {regime!r}; known: {REGIMES}")
    return [c for c in CATALOG if c.regime == regime and (allow_novel or not c.novel)]


def novel_names(regime: str) -> list[str]:
    return [c.name for c in CATALOG if c.regime == regime and c.novel]


def base_names(regime: str) -> list[str]:
    return [c.name for c in CATALOG if c.regime == regime and not c.novel]


def sample_size(cat: CategorySpec, rng: np.random.Generator) -> np.ndarray:
    """Target (l, h, w) from the category's size prior (see module docstring)."""
    mean, std = np.array(cat.mean_lhw), np.array(cat.std_lhw)
    z = np.clip(0.6 * rng.standard_normal() + 0.8 * rng.standard_normal(3), -2.5, 2.5)
    return np.maximum(mean + std * z, 0.3 * mean)  # (3,)


@dataclass
class Composite:
    """A built object in its Omni3D object frame, centred on its tight box."""

    category: CategorySpec
    mesh: Mesh  # local frame: x = l, y = h (down), z = w; centred
    dims: np.ndarray  # (3,) [w, h, l], the tight extent


def build_composite(cat: CategorySpec, rng: np.random.Generator, mats: Materials) -> Composite:
    """Sample a size, build the composite, recentre it on its tight box, read off [w, h, l].

    dims are rounded *up* to the micrometre, so the stored cuboid still encloses every vertex."""
    b = MeshBuilder()
    cat.build(b, sample_size(cat, rng), rng, mats)
    mesh = b.build()
    centre, extent = tight_extent(mesh)
    mesh.verts[:, :, :3] -= centre
    l, h, w = np.ceil(extent * 1e6) / 1e6
    return Composite(cat, mesh, np.array([w, h, l]))


def check_catalog() -> None:
    """Every name must be an Omni3D name (so ids come from the Omni3D table); raise otherwise."""
    unknown = [c.name for c in CATALOG if c.name not in NAME_TO_ID]
    if unknown:
        raise ValueError(f"synthetic categories not in Omni3D's id table: {unknown}")
    for regime in REGIMES:
        if not novel_names(regime) or not base_names(regime):
            raise ValueError(f"regime {regime} needs base and novel categories")


check_catalog()

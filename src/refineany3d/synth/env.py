"""Environment geometry per regime, built directly in the world frame (x right, y DOWN, z forward;
the ground or table top is y = 0): textured ground, road markings, buildings and trees (street);
floor, walls, ceiling, window, door, pictures (room); table top, floor and walls (tabletop).

Environment surfaces are rendered into the same z-buffer as the objects (they occlude and are
occluded), carry object id -1 and are never annotated. Returns the mesh plus the footprints of
clutter that objects must not overlap (tree trunks, poles).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import materials as mt
from . import textures as tx
from .materials import RECEIVES_SHADOW, Materials
from .mesh import MeshBuilder
from .scene import Footprint


@dataclass
class StreetLayout:
    """Road cross-section (x, metres): lane centres with travel direction, parking strips, edges."""

    lane_w: float
    lanes: list[tuple[float, int]]  # (x centre, +1 = same direction as the camera, -1 = oncoming)
    road: tuple[float, float]  # x range of the asphalt
    parking: list[float]  # x centres of parking strips
    walk: list[tuple[float, float]]  # x ranges of sidewalks / verges
    urban: bool
    obstacles: list[Footprint] = field(default_factory=list)


def quad_xz(b: MeshBuilder, x0, x1, z0, z1, y, mat) -> None:
    """Horizontal rectangle at height y (world, y down)."""
    b.quad([(x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)], mat)


def sample_street_layout(rng: np.random.Generator) -> StreetLayout:
    """Lane width 3.0-3.7 m, the camera's lane plus 0-1 lanes right and 0-2 oncoming lanes left,
    parking strips (60 % / 50 %), sidewalks 2-4.5 m, urban (65 %) or rural."""
    lane_w = rng.uniform(3.0, 3.7)
    n_left, n_right = int(rng.integers(0, 3)), int(rng.integers(0, 2))
    lanes = [(0.0, 1)] + [(k * lane_w, 1) for k in range(1, n_right + 1)]
    lanes += [(-k * lane_w, -1) for k in range(1, n_left + 1)]
    left, right = -(n_left + 0.5) * lane_w, (n_right + 0.5) * lane_w
    park = []
    if rng.random() < 0.6:
        park.append(right + 1.1)
        right += 2.2
    if rng.random() < 0.5:
        park.append(left - 1.1)
        left -= 2.2
    sw = rng.uniform(2.0, 4.5)
    return StreetLayout(
        lane_w, lanes, (left, right), park, [(left - sw, left), (right, right + sw)], urban=bool(rng.random() < 0.65)
    )


def build_street(rng: np.random.Generator, lay: StreetLayout, m: Materials) -> MeshBuilder:
    """Road with markings, sidewalks or grass verges, buildings or trees, lamp posts."""
    b = MeshBuilder()
    z0, z1 = -3.0, 170.0
    asphalt = m.add(mt.jitter(rng, (0.09, 0.09, 0.095), 0.25), tx.GRAIN, 0.35, 0.6, flags=RECEIVES_SHADOW)
    quad_xz(b, lay.road[0], lay.road[1], z0, z1, 0.0, asphalt)
    paint = m.add((0.65, 0.65, 0.62), tx.GRAIN, 0.2, 1.0, flags=RECEIVES_SHADOW)
    road_markings(b, rng, lay, paint, z1)
    (wl0, wl1), (wr0, wr1) = lay.walk
    if lay.urban:
        pave = m.add(mt.jitter(rng, (0.3, 0.29, 0.27), 0.2), tx.TILES, 0.35, 0.6, flags=RECEIVES_SHADOW)
        curb = m.add((0.45, 0.45, 0.43), tx.GRAIN, 0.2, 1.0, flags=RECEIVES_SHADOW)
        for a, c in ((wl0, wl1), (wr0, wr1)):
            quad_xz(b, a, c, z0, z1, 0.0, pave)
        quad_xz(b, wl1 - 0.25, wl1, z0, z1, -0.001, curb)
        quad_xz(b, wr0, wr0 + 0.25, z0, z1, -0.001, curb)
        buildings(b, rng, m, wl0, -1.0, z1)
        buildings(b, rng, m, wr1, 1.0, z1)
    grass = m.add(mt.jitter(rng, (0.08, 0.16, 0.04), 0.3), tx.LEAVES, 0.45, 0.5, flags=RECEIVES_SHADOW)
    far = 90.0
    quad_xz(b, -far, wl1 if not lay.urban else wl0, z0, z1, 0.0005, grass)
    quad_xz(b, wr0 if not lay.urban else wr1, far, z0, z1, 0.0005, grass)
    trees(b, rng, m, lay, z1)
    lamp_posts(b, rng, m, lay, z1)
    return b


def road_markings(b: MeshBuilder, rng, lay: StreetLayout, paint: int, z1: float) -> None:
    """Dashed lane lines between lanes, solid edge lines, a solid centre line between directions."""
    xs = sorted(x for x, _ in lay.lanes)
    dirs = {x: d for x, d in lay.lanes}
    y = -0.002
    for a, c in zip(xs[:-1], xs[1:]):
        x = (a + c) / 2
        if dirs[a] != dirs[c]:
            quad_xz(b, x - 0.08, x + 0.08, -3.0, z1, y, paint)
            continue
        z = rng.uniform(-3.0, 3.0)
        while z < z1:
            quad_xz(b, x - 0.07, x + 0.07, z, z + 3.0, y, paint)
            z += 9.0
    for x in (xs[0] - lay.lane_w / 2, xs[-1] + lay.lane_w / 2):
        quad_xz(b, x - 0.08, x + 0.08, -3.0, z1, y, paint)


def buildings(b: MeshBuilder, rng, m: Materials, x_front: float, side: float, z1: float) -> None:
    """A row of box buildings whose facades stand at x = x_front, extending away from the road."""
    z = -5.0
    while z < z1:
        width = rng.uniform(7.0, 22.0)
        height = rng.uniform(6.0, 24.0)
        depth = rng.uniform(8.0, 14.0)
        setback = rng.uniform(0.0, 2.0) if rng.random() < 0.4 else 0.0
        facade = m.add(mt.pick(rng, mt.FACADE), tx.WINDOWS, 0.85, 1.0 / (4 * rng.uniform(2.8, 3.6)))
        xa = x_front + side * setback
        xb = xa + side * depth
        b.box((min(xa, xb), -height, z), (max(xa, xb), 0.0, z + width), facade)
        z += width + (rng.uniform(1.0, 6.0) if rng.random() < 0.3 else 0.0)


def trees(b: MeshBuilder, rng, m: Materials, lay: StreetLayout, z1: float) -> None:
    """Trees on the verges (rural) or the outer sidewalk edge (urban, sparse); trunks are obstacles."""
    bark = m.add((0.12, 0.08, 0.05), tx.GRAIN, 0.3, 3.0)
    spacing = (9.0, 22.0) if not lay.urban else (14.0, 40.0)
    for (a, c), side in zip(lay.walk, (-1.0, 1.0)):
        x_edge = a if side < 0 else c
        z = rng.uniform(2.0, 12.0)
        while z < z1 - 20:
            x = x_edge + side * rng.uniform(1.0, 6.0) if not lay.urban else x_edge - side * 0.7
            height = rng.uniform(3.0, 7.0)
            leaf = m.add(mt.jitter(rng, (0.05, 0.14, 0.03), 0.3), tx.LEAVES, 0.6, 1.5)
            b.cylinder((x, -0.45 * height, z), "y", 0.9 * height, 0.18, 0.12, bark, seg=8)
            r = rng.uniform(1.4, 2.8)
            b.ellipsoid((x, -height + 0.2 * r, z), (r, 0.8 * r, r), leaf, seg=10, rings=6)
            lay.obstacles.append(Footprint(np.array([x, z]), np.eye(2), np.array([0.35, 0.35])))
            z += rng.uniform(*spacing)


def lamp_posts(b: MeshBuilder, rng, m: Materials, lay: StreetLayout, z1: float) -> None:
    """Street lights along one side: a pole, an arm over the road, a lamp head."""
    if rng.random() < 0.4:
        return
    metal = m.add((0.25, 0.26, 0.27))
    side = 1.0 if rng.random() < 0.5 else -1.0
    x = (lay.road[1] + 0.6) if side > 0 else (lay.road[0] - 0.6)
    z = rng.uniform(5.0, 20.0)
    while z < z1 - 20:
        b.cylinder((x, -4.0, z), "y", 8.0, 0.09, 0.07, metal, seg=8)
        b.box((min(x, x - side * 1.6), -8.05, z - 0.05), (max(x, x - side * 1.6), -7.95, z + 0.05), metal)
        b.box((x - side * 1.6 - 0.2, -8.05, z - 0.15), (x - side * 1.6 + 0.2, -7.9, z + 0.15), metal)
        lay.obstacles.append(Footprint(np.array([x, z]), np.eye(2), np.array([0.2, 0.2])))
        z += rng.uniform(25.0, 40.0)


@dataclass
class RoomLayout:
    """Room box in the world frame: x from -left to right, z from back_of_camera to depth, height."""

    left: float
    right: float
    depth: float
    height: float
    z_back: float = -1.0

    def floor(self) -> Footprint:
        cx, cz = (self.right - self.left) / 2, (self.depth + self.z_back) / 2
        return Footprint(
            np.array([cx, cz]), np.eye(2), np.array([(self.right + self.left) / 2, (self.depth - self.z_back) / 2])
        )


def sample_room_layout(rng: np.random.Generator) -> RoomLayout:
    """Room 3.2-7 m wide (camera off-centre by up to 30 %), 3.5-7.5 m deep, 2.4-3 m high."""
    width = rng.uniform(3.2, 7.0)
    off = rng.uniform(-0.3, 0.3) * width
    return RoomLayout(width / 2 + off, width / 2 - off, rng.uniform(3.5, 7.5), rng.uniform(2.4, 3.0))


def build_room(rng: np.random.Generator, lay: RoomLayout, m: Materials) -> MeshBuilder:
    """Floor (planks / tiles / carpet), three walls, ceiling, skirting, a window, a door, pictures."""
    b = MeshBuilder()
    kind = int(rng.integers(3))
    floor_tex, floor_col, scale = (
        (tx.PLANKS, mt.pick(rng, mt.WOOD), 1.0 / rng.uniform(0.7, 1.0)),
        (tx.TILES, mt.pick(rng, mt.PAINTED), 1.0 / rng.uniform(1.2, 2.4)),
        (tx.FABRIC, mt.pick(rng, mt.FABRIC), 3.0),
    )[kind]
    floor = m.add(floor_col, floor_tex, 0.45, scale, flags=RECEIVES_SHADOW)
    wall = m.add(mt.pick(rng, mt.WALL), tx.BLOTCH, 0.06, 0.3)
    ceiling = m.add(mt.jitter(rng, (0.85, 0.85, 0.83)), tx.BLOTCH, 0.03, 0.3)
    x0, x1, z0, z1, H = -lay.left, lay.right, lay.z_back, lay.depth, lay.height
    quad_xz(b, x0, x1, z0, z1, 0.0, floor)
    quad_xz(b, x0, x1, z0, z1, -H, ceiling)
    b.quad([(x0, 0, z1), (x1, 0, z1), (x1, -H, z1), (x0, -H, z1)], wall)
    b.quad([(x0, 0, z0), (x0, 0, z1), (x0, -H, z1), (x0, -H, z0)], wall)
    b.quad([(x1, 0, z0), (x1, 0, z1), (x1, -H, z1), (x1, -H, z0)], wall)
    skirting = m.add(mt.pick(rng, mt.PAINTED + mt.WOOD))
    b.box((x0, -0.08, z1 - 0.012), (x1, 0.0, z1), skirting)
    b.box((x0, -0.08, z0), (x0 + 0.012, 0.0, z1), skirting)
    b.box((x1 - 0.012, -0.08, z0), (x1, 0.0, z1), skirting)
    wall_openings(b, rng, lay, m)
    return b


def wall_openings(b: MeshBuilder, rng, lay: RoomLayout, m: Materials) -> None:
    """A bright window on one wall, a door and up to two framed pictures on the walls."""
    x0, x1, z1 = -lay.left, lay.right, lay.depth
    frame = m.add(mt.pick(rng, mt.PAINTED))
    outside = m.add(mt.jitter(rng, (0.85, 0.9, 1.0), 0.1), tx.BLOTCH, 0.15, 0.4, flags=mt.EMISSIVE)
    ww, wh, wy = rng.uniform(0.9, 1.8), rng.uniform(1.0, 1.5), rng.uniform(0.8, 1.0)
    side = int(rng.integers(3))
    if side == 0:
        c = rng.uniform(x0 + ww / 2 + 0.2, x1 - ww / 2 - 0.2)
        b.box((c - ww / 2 - 0.05, -wy - wh - 0.05, z1 - 0.03), (c + ww / 2 + 0.05, -wy + 0.05, z1 - 0.005), frame)
        b.box((c - ww / 2, -wy - wh, z1 - 0.035), (c + ww / 2, -wy, z1 - 0.03), outside)
    else:
        x = x0 if side == 1 else x1
        s = 1.0 if side == 1 else -1.0
        c = rng.uniform(1.0 + ww / 2, max(z1 - ww / 2 - 0.3, 1.1 + ww / 2))
        xa, xb = sorted((x + s * 0.005, x + s * 0.03))
        b.box((xa, -wy - wh - 0.05, c - ww / 2 - 0.05), (xb, -wy + 0.05, c + ww / 2 + 0.05), frame)
        xa, xb = sorted((x + s * 0.03, x + s * 0.035))
        b.box((xa, -wy - wh, c - ww / 2), (xb, -wy, c + ww / 2), outside)
    door = m.add(mt.pick(rng, mt.WOOD + mt.PAINTED), tx.WOOD, 0.2, 1.0)
    dx = rng.uniform(x0 + 0.6, x1 - 0.6)
    b.box((dx - 0.45, -2.05, z1 - 0.02), (dx + 0.45, 0.0, z1 - 0.004), door)
    for _ in range(int(rng.integers(0, 3))):
        art = m.add(mt.pick(rng, mt.BRIGHT), tx.BLOTCH, 0.8, rng.uniform(1.0, 4.0))
        pw, ph, py = rng.uniform(0.3, 0.9), rng.uniform(0.25, 0.7), rng.uniform(1.3, 1.7)
        px = rng.uniform(x0 + pw, x1 - pw)
        b.box((px - pw / 2, -py - ph / 2, z1 - 0.025), (px + pw / 2, -py + ph / 2, z1 - 0.006), art)


@dataclass
class TableLayout:
    """Table top rectangle (world x, z; the top is y = 0), table height, walls of the room."""

    x0: float
    x1: float
    z0: float
    z1: float
    height: float
    wall_z: float
    wall_x: float

    def top(self) -> Footprint:
        return Footprint(
            np.array([(self.x0 + self.x1) / 2, (self.z0 + self.z1) / 2]),
            np.eye(2),
            np.array([(self.x1 - self.x0) / 2, (self.z1 - self.z0) / 2]),
        )


def sample_table_layout(rng: np.random.Generator) -> TableLayout:
    """Table 1-2 m wide, reaching 0.9-1.6 m ahead of the camera, 0.7-0.78 m high, walls behind it."""
    half = rng.uniform(0.5, 1.0)
    off = rng.uniform(-0.3, 0.3)
    z1 = rng.uniform(0.9, 1.6)
    return TableLayout(
        -half + off, half + off, -0.35, z1, rng.uniform(0.7, 0.78), z1 + rng.uniform(0.4, 2.5), rng.uniform(1.8, 3.0)
    )


def build_tabletop(rng: np.random.Generator, lay: TableLayout, m: Materials) -> MeshBuilder:
    """Table top (wood, paint or cloth) with legs, the floor below, back and side walls."""
    b = MeshBuilder()
    kind = int(rng.integers(3))
    top_mat = (
        m.add(mt.pick(rng, mt.WOOD), tx.WOOD, 0.35, rng.uniform(1.0, 2.0), flags=RECEIVES_SHADOW),
        m.add(mt.pick(rng, mt.PAINTED), tx.BLOTCH, 0.08, 2.0, flags=RECEIVES_SHADOW),
        m.add(mt.pick(rng, mt.FABRIC), tx.FABRIC, 0.3, 12.0, flags=RECEIVES_SHADOW),
    )[kind]
    b.box((lay.x0, 0.0, lay.z0), (lay.x1, 0.035, lay.z1), top_mat)
    leg = m.add(mt.pick(rng, mt.WOOD + mt.METAL))
    for x in (lay.x0 + 0.05, lay.x1 - 0.1):
        for z in (lay.z0 + 0.05, lay.z1 - 0.1):
            b.box((x, 0.035, z), (x + 0.05, lay.height, z + 0.05), leg)
    floor = m.add(mt.pick(rng, mt.WOOD + mt.PAINTED), tx.PLANKS, 0.4, 1.2)
    wall = m.add(mt.pick(rng, mt.WALL), tx.BLOTCH, 0.06, 0.3)
    H, X, Z = lay.height, lay.wall_x, lay.wall_z
    quad_xz(b, -X, X, -2.0, Z, H, floor)
    b.quad([(-X, H, Z), (X, H, Z), (X, H - 2.8, Z), (-X, H - 2.8, Z)], wall)
    b.quad([(-X, H, -2.0), (-X, H, Z), (-X, H - 2.8, Z), (-X, H - 2.8, -2.0)], wall)
    b.quad([(X, H, -2.0), (X, H, Z), (X, H - 2.8, Z), (X, H - 2.8, -2.0)], wall)
    quad_xz(b, -X, X, -2.0, Z, H - 2.8, m.add((0.8, 0.8, 0.78)))
    return b

"""Indoor composites (SUN RGB-D / ARKitScenes-like furniture). Same frame and contract as
composites_street: design frame x forward (the side a person uses: seat front, drawer fronts,
screen), y up from 0, z to the side; target size (l, h, w)."""

from __future__ import annotations

import numpy as np

from . import materials as mt
from . import textures as tx
from .materials import Materials
from .mesh import MeshBuilder, rot_z
from .parts import drawer_fronts, legs, open_vessel


def wood(m: Materials, rng) -> int:
    return m.add(mt.pick(rng, mt.WOOD), tx.WOOD, 0.35, float(rng.uniform(0.8, 1.5)))


def fabric(m: Materials, rng) -> int:
    return m.add(mt.pick(rng, mt.FABRIC), tx.FABRIC, 0.25, 8.0)


def panel(m: Materials, rng) -> int:
    """Wood or painted board, chosen at random."""
    return wood(m, rng) if rng.random() < 0.6 else m.add(mt.pick(rng, mt.PAINTED), tx.BLOTCH, 0.06, 1.0)


def build_chair(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Seat, four legs, a slightly reclined back with two posts."""
    l, h, w = size
    frame, seat = panel(m, rng), (fabric(m, rng) if rng.random() < 0.5 else None)
    seat = frame if seat is None else seat
    sy, t = 0.5 * h, 0.045
    b.box((-l / 2 + 0.03, sy - t, -w / 2), (l / 2, sy, w / 2), seat)
    legs(b, l / 2, w / 2, sy - t, 0.035, frame, inset=0.01)
    with b.frame(rot_z(0.1), (-l / 2 + 0.03, sy, 0.0)):
        back_h = (h - sy) / np.cos(0.1)
        b.box((-0.03, 0.4 * back_h, -0.46 * w), (0.0, back_h, 0.46 * w), seat)
        for side in (-1.0, 1.0):
            b.box((-0.03, 0.0, side * 0.46 * w - 0.02), (0.0, back_h, side * 0.46 * w + 0.02), frame)


def build_table(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Top slab on four legs with an apron."""
    l, h, w = size
    mat = panel(m, rng)
    top = 0.035
    b.box((-l / 2, h - top, -w / 2), (l / 2, h, w / 2), mat)
    b.box((-l / 2 + 0.06, h - top - 0.08, -w / 2 + 0.06), (l / 2 - 0.06, h - top, w / 2 - 0.06), mat)
    legs(b, l / 2, w / 2, h - top, 0.05, mat, inset=0.04)


def build_desk(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Top, a drawer pedestal on one side, a side panel on the other, a modesty panel at the back."""
    l, h, w = size
    mat, handle = panel(m, rng), m.add((0.5, 0.5, 0.5))
    top = 0.03
    b.box((-l / 2, h - top, -w / 2), (l / 2, h, w / 2), mat)
    ped = min(0.42, 0.4 * w)
    side = 1.0 if rng.random() < 0.5 else -1.0
    z0, z1 = sorted((side * w / 2, side * (w / 2 - ped)))
    b.box((-l / 2 + 0.02, 0.0, z0 + 0.01), (l / 2 - 0.03, h - top, z1), mat)
    drawer_fronts(b, l / 2 - 0.03, 3, 1, 0.02, h - top - 0.01, z0 + 0.02, z1 - 0.01, mat, handle)
    zp0, zp1 = sorted((-side * w / 2 + 0.01, -side * (w / 2 - 0.03)))
    b.box((-l / 2 + 0.02, 0.0, zp0), (l / 2 - 0.02, h - top, zp1), mat)
    b.box((-l / 2 + 0.02, 0.3 * h, -w / 2 + 0.04), (-l / 2 + 0.04, h - top, w / 2 - 0.04), mat)


def build_sofa(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Base, seat cushions, back cushion, two armrests, small feet."""
    l, h, w = size
    cloth, feet = fabric(m, rng), m.add((0.08, 0.05, 0.03))
    arm = min(0.2, 0.12 * w)
    base_y = 0.1 * h
    b.box((-l / 2, base_y, -w / 2 + arm), (l / 2 - 0.02, 0.42 * h, w / 2 - arm), cloth)
    n = 2 if w < 1.7 else 3
    span = (w - 2 * arm) / n
    for i in range(n):
        z0 = -w / 2 + arm + i * span
        b.box((-l / 2 + 0.22 * l, 0.42 * h, z0 + 0.005), (l / 2, 0.53 * h, z0 + span - 0.005), cloth)
    b.tapered_box(
        (-l / 2, base_y, -w / 2 + arm),
        (-l / 2 + 0.25 * l, h, w / 2 - arm),
        (-l / 2, -w / 2 + arm),
        (-l / 2 + 0.18 * l, w / 2 - arm),
        cloth,
    )
    for s in (-1.0, 1.0):
        z0, z1 = sorted((s * w / 2, s * (w / 2 - arm)))
        b.box((-l / 2, base_y, z0), (l / 2, 0.68 * h, z1), cloth)
    legs(b, l / 2, w / 2, base_y, 0.05, feet, inset=0.03)


def build_bed(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Frame, mattress, blanket over the foot end, two pillows, headboard at -x, legs."""
    l, h, w = size
    frame, sheet = panel(m, rng), m.add((0.85, 0.85, 0.82), tx.FABRIC, 0.1, 6.0)
    blanket, pillow = fabric(m, rng), m.add(mt.jitter(rng, (0.9, 0.9, 0.88)), tx.FABRIC, 0.08, 6.0)
    fy, my = 0.3 * h, 0.5 * h
    b.box((-l / 2 + 0.05, 0.1 * h, -w / 2), (l / 2, fy, w / 2), frame)
    b.box((-l / 2 + 0.06, fy, -w / 2 + 0.02), (l / 2 - 0.02, my, w / 2 - 0.02), sheet)
    b.box((-0.2 * l, fy + 0.02, -w / 2 + 0.005), (l / 2 - 0.005, my + 0.025, w / 2 - 0.005), blanket)
    for s in (-1.0, 1.0) if w > 1.2 else (0.0,):
        b.ellipsoid((-l / 2 + 0.3, my + 0.06, s * w / 4), (0.2, 0.07, min(0.33, w / 4.5)), pillow, seg=10, rings=5)
    b.box((-l / 2, 0.0, -w / 2), (-l / 2 + 0.06, h, w / 2), frame)
    legs(b, l / 2, w / 2, 0.1 * h, 0.06, frame, inset=0.0)


def build_cabinet(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Body on a recessed plinth, two doors (or drawers) with handles on the front."""
    l, h, w = size
    body, handle, dark = panel(m, rng), m.add((0.55, 0.55, 0.55)), m.add((0.05, 0.05, 0.05))
    b.box((-l / 2 + 0.03, 0.0, -w / 2 + 0.03), (l / 2 - 0.05, 0.07, w / 2 - 0.03), dark)
    b.box((-l / 2, 0.07, -w / 2), (l / 2 - 0.02, h, w / 2), body)
    rows, cols = (1, 2) if rng.random() < 0.6 else (3, 1)
    drawer_fronts(b, l / 2 - 0.02, rows, cols, 0.08, h - 0.02, -w / 2 + 0.01, w / 2 - 0.01, body, handle)


def build_night_stand(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Small body on short legs with two drawers."""
    l, h, w = size
    body, handle = panel(m, rng), m.add((0.6, 0.55, 0.4))
    b.box((-l / 2, 0.08, -w / 2), (l / 2 - 0.03, h, w / 2), body)
    legs(b, l / 2 - 0.015, w / 2, 0.08, 0.035, body, inset=0.01)
    drawer_fronts(b, l / 2 - 0.03, 2, 1, 0.1, h - 0.03, -w / 2 + 0.02, w / 2 - 0.02, body, handle)


def build_dresser(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Wide body with a 3 x 2 drawer grid, an overhanging top slab, short legs."""
    l, h, w = size
    body, handle = panel(m, rng), m.add((0.6, 0.55, 0.4))
    b.box((-l / 2 + 0.01, 0.08, -w / 2 + 0.015), (l / 2 - 0.03, h - 0.03, w / 2 - 0.015), body)
    b.box((-l / 2, h - 0.03, -w / 2), (l / 2, h, w / 2), body)
    legs(b, l / 2 - 0.02, w / 2 - 0.015, 0.08, 0.04, body, inset=0.01)
    drawer_fronts(b, l / 2 - 0.03, 3, 2, 0.1, h - 0.04, -w / 2 + 0.03, w / 2 - 0.03, body, handle)


def build_lamp(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Floor lamp: round base, thin pole, glowing frustum shade."""
    l, h, w = size
    metal = m.add(mt.pick(rng, mt.METAL))
    shade = m.add(mt.jitter(rng, (0.95, 0.85, 0.6)) * rng.uniform(0.7, 1.0), tx.FABRIC, 0.1, 8.0, flags=mt.EMISSIVE)
    rad = min(l, w) / 2
    b.cylinder((0.0, 0.015, 0.0), "y", 0.03, 0.6 * rad, 0.6 * rad, metal, seg=14)
    sh = 0.28 * h
    b.cylinder((0.0, (h - sh) / 2, 0.0), "y", h - sh - 0.03, 0.015, 0.015, metal, seg=6, caps=False)
    b.cylinder((0.0, h - sh / 2, 0.0), "y", sh, rad, 0.7 * rad, shade, seg=16)


def build_bookcase(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Open shelving: sides, top, bottom, back, n shelves, each filled with random books."""
    l, h, w = size
    frame, back = panel(m, rng), m.add((0.35, 0.3, 0.25))
    t = 0.02
    b.box((-l / 2, 0.0, -w / 2), (l / 2, h, -w / 2 + t), frame)
    b.box((-l / 2, 0.0, w / 2 - t), (l / 2, h, w / 2), frame)
    b.box((-l / 2, h - t, -w / 2 + t), (l / 2, h, w / 2 - t), frame)
    b.box((-l / 2, 0.0, -w / 2 + t), (-l / 2 + 0.01, h - t, w / 2 - t), back)
    n = max(2, int(round(h / 0.38)))
    levels = np.linspace(0.05, h - t, n + 1)
    for y0, y1 in zip(levels[:-1], levels[1:]):
        b.box((-l / 2 + 0.01, y0 - t, -w / 2 + t), (l / 2, y0, w / 2 - t), frame)
        shelf_books(b, rng, m, y0, y1 - t, -w / 2 + t, w / 2 - t, -l / 2 + 0.02, l / 2 - 0.03)


def shelf_books(b: MeshBuilder, rng, m: Materials, y0, y1, z0, z1, x0, x1) -> None:
    """Books standing on a shelf from z0 to z1, random thickness/height/colour, some gaps."""
    z = z0 + rng.uniform(0.0, 0.1)
    gap = y1 - y0
    colours = [m.add(mt.pick(rng, mt.BRIGHT + mt.FABRIC)) for _ in range(4)]
    while z < z1 - 0.04:
        if rng.random() < 0.12:
            z += rng.uniform(0.05, 0.2)
            continue
        thick = rng.uniform(0.018, 0.05)
        top = y0 + gap * rng.uniform(0.55, 0.92)
        depth = (x1 - x0) * rng.uniform(0.7, 1.0)
        b.box((x0, y0, z), (x0 + depth, top, min(z + thick, z1)), colours[int(rng.integers(4))])
        z += thick + 0.002


def build_box(b: MeshBuilder, size, rng, m: Materials) -> None:
    """A cardboard (or plastic storage) box: exactly one cuboid, so its silhouette is the cuboid's."""
    l, h, w = size
    colour = mt.jitter(rng, (0.55, 0.38, 0.2)) if rng.random() < 0.7 else mt.pick(rng, mt.BRIGHT)
    b.box((-l / 2, 0.0, -w / 2), (l / 2, h, w / 2), m.add(colour, tx.GRAIN, 0.18, 2.0))


def build_bin(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Waste bin: an open frustum widening upwards, dark inside."""
    l, h, w = size
    body, inside = m.add(mt.pick(rng, mt.BRIGHT + mt.METAL), tx.BLOTCH, 0.08, 2.0), m.add((0.02, 0.02, 0.02))
    rad = min(l, w) / 2
    open_vessel(b, 0.0, h, 0.8 * rad, rad, body, inside, wall=0.04, floor_y=0.1, seg=16)


def screen(b: MeshBuilder, l: float, h: float, w: float, rng, m: Materials, bezel_d: float, stand_h: float) -> None:
    """A flat screen facing +x on a stand: base plate, neck, panel with an emissive picture."""
    case = m.add(mt.pick(rng, [(0.03, 0.03, 0.03), (0.1, 0.1, 0.11), (0.6, 0.6, 0.62)]))
    picture = m.add(
        mt.jitter(rng, (0.12, 0.16, 0.22), 0.4), tx.BLOTCH, 0.6, float(rng.uniform(0.5, 2.0)), flags=mt.EMISSIVE
    )
    b.box((-l / 2, 0.0, -0.3 * w), (l / 2, 0.02, 0.3 * w), case)
    b.box((-0.04, 0.02, -0.04), (0.0, stand_h + 0.05, 0.04), case)
    b.box((0.0, stand_h, -w / 2), (bezel_d, h, w / 2), case)
    b.box((bezel_d, stand_h + 0.02, -w / 2 + 0.02), (bezel_d + 0.003, h - 0.02, w / 2 - 0.02), picture)


def build_television(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Flat TV on a low stand, screen facing +x."""
    l, h, w = size
    screen(b, l, h, w, rng, m, bezel_d=min(0.05, l / 3), stand_h=0.08 * h)


def build_monitor(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Computer monitor on a tall neck, screen facing +x."""
    l, h, w = size
    screen(b, l, h, w, rng, m, bezel_d=min(0.03, l / 4), stand_h=0.25 * h)


def build_potted_plant(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Terracotta (or glazed) pot with soil, a stem, and a cluster of leafy blobs."""
    l, h, w = size
    pot = m.add(mt.pick(rng, [(0.55, 0.25, 0.12), (0.8, 0.8, 0.78), (0.1, 0.2, 0.35)]), tx.GRAIN, 0.1, 3.0)
    soil, leaf = m.add((0.08, 0.05, 0.03)), m.add(mt.jitter(rng, (0.08, 0.3, 0.06), 0.2), tx.LEAVES, 0.6, 6.0)
    rad = min(l, w) / 2
    ph = 0.3 * h
    b.cylinder((0.0, ph / 2, 0.0), "y", ph, 0.55 * rad, 0.7 * rad, pot, cap_mat=soil, seg=14)
    b.cylinder((0.0, 0.5 * h, 0.0), "y", 0.4 * h, 0.015, 0.015, leaf, seg=6, caps=False)
    n = int(rng.integers(3, 6))
    for k in range(n):
        a = 2 * np.pi * k / n + rng.uniform(-0.3, 0.3)
        rr = rad * rng.uniform(0.25, 0.45)
        cy = rng.uniform(0.55, 0.8) * h
        c = (0.45 * rad * np.cos(a), cy, 0.45 * rad * np.sin(a))
        b.ellipsoid(c, (rr, min(rr * 1.2, h - cy), rr), leaf, seg=8, rings=5)
    b.ellipsoid((0.0, 0.82 * h, 0.0), (0.4 * rad, 0.18 * h, 0.4 * rad), leaf, seg=8, rings=5)

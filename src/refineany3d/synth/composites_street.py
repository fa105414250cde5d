"""Street composites: vehicles, people on foot and on bikes, road furniture.

Each builder draws one object of target size (l, h, w) into a MeshBuilder, in the design frame
(x forward = the heading, y up from the ground at 0, z to the side), inside
[-l/2, l/2] x [0, h] x [-w/2, w/2] up to a few millimetres (lights, panes); the stored box is the
tight extent of what was drawn (mesh.tight_extent), never the target.
"""

from __future__ import annotations

import numpy as np

from . import materials as mt
from . import textures as tx
from .materials import Materials
from .mesh import MeshBuilder
from .parts import bar, glass_quad, side_windows, wheels


def paint(m: Materials, rng, palette) -> int:
    return m.add(mt.pick(rng, palette), tx.BLOTCH, 0.08, 0.5)


def vehicle_lights(b: MeshBuilder, m: Materials, l: float, y0: float, y1: float, half: float) -> None:
    """Head lights at the front (+x) and red tail lights at the back."""
    head = m.add((0.9, 0.88, 0.75), flags=mt.EMISSIVE)
    tail = m.add((0.5, 0.02, 0.02), flags=mt.EMISSIVE)
    for side in (-1.0, 1.0):
        z0, z1 = sorted((side * half * 0.62, side * half * 0.9))
        b.box((l / 2 - 0.03, y0, z0), (l / 2 + 0.006, y1, z1), head)
        b.box((-l / 2 - 0.006, y0, z0), (-l / 2 + 0.03, y1, z1), tail)


def windshield(
    b: MeshBuilder, x_lo: float, y_lo: float, x_hi: float, y_hi: float, half: float, glass: int, front: bool = True
) -> None:
    """A pane on the slanted plane through (x_lo, y_lo) and (x_hi, y_hi), spanning z = +-half."""
    d = np.array([x_hi - x_lo, y_hi - y_lo, 0.0])
    n = np.array([d[1], -d[0], 0.0]) * (1 if front else -1)
    a, c = np.array([x_lo, y_lo, 0.0]) + 0.1 * d, np.array([x_lo, y_lo, 0.0]) + 0.9 * d
    corners = [a + [0, 0, -half], a + [0, 0, half], c + [0, 0, half], c + [0, 0, -half]]
    glass_quad(b, corners, n, glass)


def build_car(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Body (tapered hood/boot) + glass cabin with roof + 4 wheels + lights."""
    l, h, w = size
    body, glass = paint(m, rng, mt.CAR_PAINT), m.add(mt.GLASS)
    tyre, hub = m.add(mt.RUBBER), m.add((0.4, 0.4, 0.42))
    r = min(0.21 * h, 0.36)
    belt = 0.52 * h
    b.tapered_box((-l / 2, 0.45 * r, -w / 2), (l / 2, belt, w / 2), (-0.48 * l, -0.47 * w), (0.44 * l, 0.47 * w), body)
    cx0, cx1 = -0.40 * l + rng.uniform(-0.03, 0.03) * l, 0.22 * l + rng.uniform(-0.03, 0.03) * l
    tx0, tx1 = -0.31 * l, 0.02 * l
    b.tapered_box((cx0, belt, -0.45 * w), (cx1, 0.96 * h, 0.45 * w), (tx0, -0.39 * w), (tx1, 0.39 * w), glass)
    b.box((tx0 - 0.01, 0.96 * h, -0.39 * w), (tx1 + 0.01, h, 0.39 * w), body)
    for side in (-1.0, 1.0):  # B-pillars in body colour over the side glass
        xm = 0.5 * (cx0 + cx1) - 0.05 * l
        z0, z1 = sorted((side * 0.40 * w, side * 0.455 * w))
        b.box((xm - 0.04, belt, z0), (xm + 0.04, 0.95 * h, z1), body)
    wheels(b, (0.32 * l, -0.3 * l), r, 0.13 * w, 0.49 * w, tyre, hub)
    vehicle_lights(b, m, l, 0.36 * h, 0.44 * h, w / 2)


def build_van(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Tall box body with a short sloped nose, windshield, side windows, wheels, lights."""
    l, h, w = size
    body, glass = paint(m, rng, mt.TRUCK_PAINT + mt.CAR_PAINT[:3]), m.add(mt.GLASS)
    tyre, hub = m.add(mt.RUBBER), m.add((0.4, 0.4, 0.42))
    r = min(0.16 * h, 0.36)
    b.box((-l / 2, 0.45 * r, -w / 2), (l / 2, 0.42 * h, w / 2), body)
    b.tapered_box((-l / 2, 0.42 * h, -w / 2), (0.40 * l, h, w / 2), (-l / 2, -0.47 * w), (0.22 * l, 0.47 * w), body)
    windshield(b, 0.40 * l, 0.47 * h, 0.22 * l, 0.95 * h, 0.42 * w, glass)
    side_windows(b, -0.05 * l, 0.3 * l, 0.58 * h, 0.86 * h, 0.485 * w, glass)
    wheels(b, (0.33 * l, -0.32 * l), r, 0.12 * w, 0.49 * w, tyre, hub)
    vehicle_lights(b, m, l, 0.3 * h, 0.36 * h, w / 2)


def build_truck(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Cab at the front, cargo box behind, dark chassis, 3 axles."""
    l, h, w = size
    cab, cargo = paint(m, rng, mt.TRUCK_PAINT), m.add(mt.pick(rng, mt.PAINTED), tx.BLOTCH, 0.12, 0.2)
    glass, dark = m.add(mt.GLASS), m.add((0.05, 0.05, 0.05))
    tyre, hub = m.add(mt.RUBBER), m.add((0.35, 0.35, 0.35))
    r = min(0.15 * h, 0.55)
    cab_x = l / 2 - min(0.3 * l, 2.4)
    b.box((-l / 2 + 0.2, 0.7 * r, -0.42 * w), (l / 2 - 0.1, 1.5 * r, 0.42 * w), dark)
    b.tapered_box((cab_x, 1.2 * r, -w / 2), (l / 2, 0.82 * h, w / 2), (cab_x, -0.46 * w), (l / 2 - 0.12, 0.46 * w), cab)
    windshield(b, l / 2, 0.55 * h, l / 2 - 0.12, 0.8 * h, 0.4 * w, glass)
    b.box((-l / 2, 1.55 * r, -w / 2), (cab_x - 0.15, h, w / 2), cargo)
    wheels(b, (l / 2 - 0.6 * (l / 2 - cab_x) - 0.3, -0.25 * l, -0.25 * l - 2.4 * r), r, 0.14 * w, 0.48 * w, tyre, hub)
    vehicle_lights(b, m, l, 1.3 * r, 1.6 * r, w / 2)


def build_bus(b: MeshBuilder, size, rng, m: Materials, tram: bool = False) -> None:
    """Long body, window band on both sides and front, colour stripe, wheels (tram: bogies + pantograph)."""
    l, h, w = size
    body, glass = paint(m, rng, mt.TRUCK_PAINT), m.add(mt.GLASS)
    stripe = m.add(mt.pick(rng, mt.BRIGHT))
    tyre, hub, dark = m.add(mt.RUBBER), m.add((0.35, 0.35, 0.35)), m.add((0.06, 0.06, 0.06))
    top = 0.88 * h if tram else h
    y0 = 0.16 * h if tram else 0.12 * h
    b.tapered_box((-l / 2, y0, -w / 2), (l / 2, top, w / 2), (-l / 2, -0.46 * w), (l / 2, 0.46 * w), body)
    side_windows(b, -0.44 * l, 0.42 * l, 0.5 * h, 0.8 * h, 0.49 * w, glass)
    side_windows(b, -0.5 * l + 0.05, 0.5 * l - 0.05, 0.36 * h, 0.42 * h, 0.492 * w, stripe)
    b.box((l / 2 - 0.002, 0.45 * h, -0.44 * w), (l / 2 + 0.006, 0.84 * top, 0.44 * w), glass)
    if tram:
        for x in (-0.3 * l, 0.3 * l):
            b.box((x - 1.0, 0.0, -0.4 * w), (x + 1.0, y0 + 0.02, 0.4 * w), dark)
        bar(b, (-0.15 * l, top, 0.0), (0.0, h, 0.0), 0.05, dark, 0.6 * w)
        bar(b, (0.05 * l, top, 0.0), (0.0, h, 0.0), 0.05, dark, 0.6 * w)
    else:
        r = min(0.16 * h, 0.5)
        wheels(b, (0.3 * l, -0.3 * l), r, 0.12 * w, 0.48 * w, tyre, hub)
    vehicle_lights(b, m, l, 0.2 * h, 0.26 * h, w / 2)


def build_tram(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Long two-tone body with window bands, bogies underneath and a pantograph on the roof."""
    build_bus(b, size, rng, m, tram=True)


def build_trailer(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Cargo box on rear axles, a tow bar and two support legs at the front."""
    l, h, w = size
    cargo, dark = m.add(mt.pick(rng, mt.PAINTED), tx.BLOTCH, 0.15, 0.2), m.add((0.07, 0.07, 0.07))
    tyre, hub = m.add(mt.RUBBER), m.add((0.35, 0.35, 0.35))
    r = min(0.13 * h, 0.5)
    front = l / 2 - min(0.1 * l, 1.2)
    b.box((-l / 2, 2.1 * r, -w / 2), (front, h, w / 2), cargo)
    b.box((-l / 2 + 0.3, 1.6 * r, -0.4 * w), (front - 0.3, 2.1 * r, 0.4 * w), dark)
    bar(b, (front - 0.3, 2.2 * r, 0.0), (l / 2, 2.2 * r, 0.0), 0.12, dark)
    for side in (-1.0, 1.0):
        b.box((front - 1.2, 0.0, side * 0.3 * w - 0.05), (front - 1.1, 2.1 * r, side * 0.3 * w + 0.05), dark)
    wheels(b, (-0.3 * l, -0.3 * l - 2.3 * r), r, 0.13 * w, 0.48 * w, tyre, hub)


def person(b: MeshBuilder, h: float, w: float, stride: float, m: Materials, rng, arms_forward: bool = False) -> None:
    """Stacked parts: two legs in stride with shoes, torso, two swinging arms, neck, head with hair."""
    shirt = m.add(mt.pick(rng, mt.CLOTHES), tx.FABRIC, 0.15, 6.0)
    trousers = m.add(mt.pick(rng, mt.CLOTHES), tx.FABRIC, 0.15, 6.0)
    skin, shoe = m.add(mt.pick(rng, mt.SKIN)), m.add((0.03, 0.03, 0.03))
    hair = m.add(mt.pick(rng, [(0.03, 0.02, 0.01), (0.25, 0.15, 0.05), (0.5, 0.4, 0.3)]))
    hip, shoulder = 0.48 * h, 0.81 * h
    half = stride / 2
    for side, fwd in ((-1.0, 1.0), (1.0, -1.0)):
        z = side * 0.2 * w
        foot = np.array([fwd * half, 0.05, z])
        bar(b, (0.0, hip, z), foot, 0.13, trousers)
        b.box((foot[0] - 0.05, 0.0, z - 0.05), (foot[0] + 0.14, 0.08, z + 0.05), shoe)
    b.tapered_box((-0.1, hip - 0.05, -0.33 * w), (0.1, shoulder, 0.33 * w), (-0.11, -0.44 * w), (0.11, 0.44 * w), shirt)
    for side, fwd in ((-1.0, -1.0), (1.0, 1.0)):
        z = side * (0.5 * w - 0.045)
        hand = (0.45 * h * 0.8, shoulder - 0.1, z) if arms_forward else (fwd * 0.35 * half + 0.02, hip - 0.02, z)
        bar(b, (0.0, shoulder - 0.02, z), hand, 0.085, shirt)
    b.cylinder((0.0, shoulder + 0.035 * h, 0.0), "y", 0.07 * h, 0.05, 0.05, skin, seg=8)
    hr = np.array([0.058 * h, 0.066 * h, 0.05 * h])
    b.ellipsoid((0.0, h - hr[1] - 0.004, 0.0), hr, skin)
    b.ellipsoid((-0.008, h - hr[1] + 0.003, 0.0), hr * [1.02, 0.98, 1.05], hair, rings=4)


def build_pedestrian(b: MeshBuilder, size, rng, m: Materials) -> None:
    """A walking person (stacked parts, see `person`); the stride spans the length."""
    l, h, w = size
    person(b, h, w, max(l - 0.2, 0.05), m, rng)


def bicycle(
    b: MeshBuilder, l: float, w: float, m: Materials, rng, r: float | None = None, bar_y: float | None = None
) -> tuple[float, float]:
    """Two wheels, diamond frame, handlebar (spanning z = +-w/2, at bar_y, default 2.35 r) and
    saddle; returns (saddle, bar) heights."""
    frame = m.add(mt.pick(rng, mt.BRIGHT))
    tyre, spokes, dark = m.add(mt.RUBBER), m.add((0.35, 0.35, 0.36), tx.STRIPES, 0.5, 8.0), m.add((0.05, 0.05, 0.05))
    r = 0.19 * l if r is None else r
    xr, xf = -l / 2 + r, l / 2 - r
    for x in (xr, xf):
        b.cylinder((x, r, 0.0), "z", 0.045, r, r, tyre, cap_mat=spokes, seg=16)
    seat_y, bar_y = 2.15 * r, (2.35 * r if bar_y is None else bar_y)
    bb = (xr + 0.42 * (xf - xr), 0.95 * r, 0.0)  # bottom bracket
    seat_tube_top = (xr + 0.3 * (xf - xr), 1.95 * r, 0.0)
    head = (xf - 0.12 * r, 1.95 * r, 0.0)
    for p, q in (
        ((xr, r, 0.0), bb),
        ((xr, r, 0.0), seat_tube_top),
        (bb, seat_tube_top),
        (bb, head),
        (seat_tube_top, head),
        ((xf, r, 0.0), (head[0] - 0.05, bar_y, 0.0)),
    ):
        bar(b, p, q, 0.035, frame)
    bar(b, (head[0] - 0.08, bar_y, -w / 2), (head[0] - 0.08, bar_y, w / 2), 0.03, dark)
    b.box((seat_tube_top[0] - 0.12, seat_y - 0.04, -0.07), (seat_tube_top[0] + 0.1, seat_y, 0.07), dark)
    return seat_y, bar_y


def build_bicycle(b: MeshBuilder, size, rng, m: Materials) -> None:
    """A parked bicycle: two wheels, diamond frame, raised handlebar, saddle."""
    l, h, w = size
    bicycle(b, l, w, m, rng, r=min(0.19 * l, h / 2.6), bar_y=h - 0.015)


def build_cyclist(b: MeshBuilder, size, rng, m: Materials) -> None:
    """A bicycle plus a seated rider leaning forward (torso, legs to the pedals, arms to the bar, head)."""
    l, h, w = size
    r = min(0.19 * l, 0.36)
    seat_y, bar_y = bicycle(b, l, w, m, rng, r=r)
    shirt, trousers = m.add(mt.pick(rng, mt.CLOTHES), tx.FABRIC, 0.15, 6.0), m.add(mt.pick(rng, mt.CLOTHES))
    skin, helmet = m.add(mt.pick(rng, mt.SKIN)), m.add(mt.pick(rng, mt.BRIGHT))
    xr, xf = -l / 2 + r, l / 2 - r
    hip = np.array([xr + 0.28 * (xf - xr), seat_y + 0.06, 0.0])
    head_r = np.array([0.11, 0.12, 0.1])
    head_c = np.array([hip[0] + 0.35 * (xf - xr), h - head_r[1], 0.0])
    shoulder = np.array([head_c[0] - 0.12, head_c[1] - 0.2, 0.0])
    bar(b, hip, shoulder, 0.2, shirt, 0.5 * w)
    for side in (-1.0, 1.0):
        z = side * 0.12
        knee = (hip[0] + 0.3, 0.62 * seat_y + 0.25, z)
        bar(b, hip + [0, 0, z], knee, 0.12, trousers)
        bar(b, knee, (hip[0] + 0.12 * (xf - xr), 0.55 * r, z), 0.1, trousers)
        bar(b, shoulder + [0, -0.02, side * 0.2], (xf - 0.2 * r, bar_y, side * 0.3 * w), 0.07, shirt)
    b.ellipsoid(head_c, head_r, skin)
    b.ellipsoid(head_c + [0, 0.035, 0], head_r * [1.15, 0.8, 1.15], helmet, rings=4)


def build_motorcycle(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Two thick wheels, engine block, tank, seat, fork, handlebar and headlight."""
    l, h, w = size
    body, dark = paint(m, rng, mt.BRIGHT + mt.CAR_PAINT[:2]), m.add((0.06, 0.06, 0.06))
    tyre, hub, chrome = m.add(mt.RUBBER), m.add((0.45, 0.45, 0.45)), m.add((0.6, 0.6, 0.62))
    r = min(0.15 * l, 0.34)
    xr, xf = -l / 2 + r, l / 2 - r
    for x in (xr, xf):
        b.cylinder((x, r, 0.0), "z", 0.13, r, r, tyre, cap_mat=hub, seg=14)
    b.box((xr + 0.35 * r, 0.6 * r, -0.17), (xf - 0.6 * r, 1.6 * r, 0.17), dark)
    b.tapered_box(
        (xr + 0.9 * r, 1.6 * r, -0.16), (xf - 0.5 * r, 2.3 * r, 0.16), (xr + 1.1 * r, -0.12), (xf - 0.8 * r, 0.12), body
    )
    b.box((xr - 0.1 * r, 1.7 * r, -0.14), (xr + 1.2 * r, 2.1 * r, 0.14), dark)
    bar_y = max(0.75 * h, 2.4 * r)
    bar(b, (xf, r, 0.0), (xf - 0.35 * r, bar_y, 0.0), 0.06, chrome, 0.16)
    bar(b, (xf - 0.4 * r, bar_y, -w / 2), (xf - 0.4 * r, bar_y, w / 2), 0.035, dark)
    b.cylinder(
        (xf - 0.2 * r, 0.9 * bar_y, 0.0),
        "x",
        0.08,
        0.09,
        0.09,
        chrome,
        cap_mat=m.add((0.9, 0.9, 0.8), flags=mt.EMISSIVE),
    )
    screen = m.add((0.05, 0.06, 0.07))
    b.quad(
        [(xf - 0.2 * r, bar_y, -0.2), (xf - 0.2 * r, bar_y, 0.2), (xf - 0.45 * r, h, 0.2), (xf - 0.45 * r, h, -0.2)],
        screen,
    )


def build_traffic_cone(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Square rubber base, orange frustum with a white reflective band."""
    l, h, w = size
    orange = m.add((0.95, 0.22, 0.02), tx.GRAIN, 0.1, 4.0)
    white, base = m.add((0.85, 0.85, 0.85)), m.add((0.04, 0.04, 0.04))
    r0 = 0.36 * min(l, w)
    b.box((-l / 2, 0.0, -w / 2), (l / 2, 0.035, w / 2), base)
    y0, r1 = 0.035, 0.06 * min(l, w)
    b.cylinder((0.0, (y0 + h) / 2, 0.0), "y", h - y0, r0, r1, orange, seg=14)
    ya, yb = y0 + 0.5 * (h - y0), y0 + 0.68 * (h - y0)
    ra, rb = r0 + (r1 - r0) * 0.5, r0 + (r1 - r0) * 0.68
    b.cylinder((0.0, (ya + yb) / 2, 0.0), "y", yb - ya, ra * 1.03, rb * 1.03, white, seg=14, caps=False)


def build_barrier(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Jersey barrier (concrete) or a red/white plastic one: a trapezoid section along its length."""
    l, h, w = size
    if rng.random() < 0.5:
        mat = m.add(mt.jitter(rng, (0.55, 0.55, 0.52)), tx.GRAIN, 0.25, 1.0)
    else:
        mat = m.add(mt.jitter(rng, (0.8, 0.1, 0.05)), tx.STRIPES, 0.6, 0.8)
    b.tapered_box((-l / 2, 0.0, -w / 2), (l / 2, 0.25 * h, w / 2), (-l / 2, -0.3 * w), (l / 2, 0.3 * w), mat)
    b.tapered_box((-l / 2, 0.25 * h, -0.3 * w), (l / 2, h, 0.3 * w), (-l / 2, -0.17 * w), (l / 2, 0.17 * w), mat)


def build_cart(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Shopping cart: tapered wire basket, handle, frame and four castors."""
    l, h, w = size
    wire, dark = m.add((0.6, 0.6, 0.62), tx.TILES, 0.7, 12.0), m.add((0.08, 0.08, 0.08))
    handle = m.add(mt.pick(rng, mt.BRIGHT))
    b.tapered_box(
        (-0.36 * l, 0.45 * h, -0.4 * w),
        (0.5 * l, 0.93 * h, 0.4 * w),
        (-0.48 * l, -w / 2 + 0.02),
        (0.5 * l, w / 2 - 0.02),
        wire,
    )
    bar(b, (-l / 2, h - 0.02, -w / 2), (-l / 2, h - 0.02, w / 2), 0.035, handle)
    for side in (-1.0, 1.0):
        z_side = side * (w / 2 - 0.03)
        bar(b, (-0.48 * l, 0.93 * h, z_side), (-l / 2 + 0.01, h - 0.02, z_side), 0.025, wire)
        for x in (-0.35 * l, 0.42 * l):
            z = side * 0.36 * w
            bar(b, (x, 0.09, z), (x, 0.45 * h, z), 0.025, wire)
            b.cylinder((x, 0.045, z), "z", 0.03, 0.045, 0.045, dark, seg=8)

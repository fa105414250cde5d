"""Reusable parts of composite objects: bars between two points, wheels, drawer fronts, glass.

All functions draw into a MeshBuilder in the design frame (x forward, y up, z side).
"""

from __future__ import annotations

import numpy as np

from .mesh import MeshBuilder, cross3


def bar(b: MeshBuilder, p, q, thick: float, mat: int, thick_z: float | None = None) -> None:
    """A square-section bar from point p to point q (design frame), thick x thick_z in section."""
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    d = q - p
    length = float(np.sqrt(d @ d))
    if length < 1e-9:
        return
    e1 = d / length
    helper = np.array([0.0, 0.0, 1.0]) if abs(e1[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e2 = cross3(helper, e1)
    e2 /= np.sqrt(e2 @ e2)
    e3 = cross3(e1, e2)
    tz = thick if thick_z is None else thick_z
    with b.frame(np.stack([e1, e2, e3], axis=1), p):
        b.box((0.0, -thick / 2, -tz / 2), (length, thick / 2, tz / 2), mat)


def wheels(
    b: MeshBuilder, xs, radius: float, tyre_w: float, half_track: float, tyre: int, hub: int, seg: int = 12
) -> None:
    """Pairs of wheels (axis along z) touching y = 0, at the given x positions."""
    for x in xs:
        for side in (-1.0, 1.0):
            centre = (x, radius, side * (half_track - tyre_w / 2))
            b.cylinder(centre, "z", tyre_w, radius, radius, tyre, cap_mat=hub, seg=seg)


def glass_quad(b: MeshBuilder, corners, normal, mat: int, offset: float = 0.004) -> None:
    """A window pane: quad (4, 3) pushed `offset` metres along its outward normal (avoids z-fighting)."""
    n = np.asarray(normal, dtype=np.float64)
    n /= np.linalg.norm(n)
    b.quad(np.asarray(corners, dtype=np.float64) + offset * n, mat)


def side_windows(
    b: MeshBuilder, x0: float, x1: float, y0: float, y1: float, half_w: float, mat: int, depth: float = 0.004
) -> None:
    """Window bands on both sides (z = +-half_w), protruding `depth`."""
    for side in (-1.0, 1.0):
        z_in, z_out = side * (half_w - 0.002), side * (half_w + depth)
        b.box((x0, y0, min(z_in, z_out)), (x1, y1, max(z_in, z_out)), mat)


def drawer_fronts(
    b: MeshBuilder,
    x_face: float,
    rows: int,
    cols: int,
    y0: float,
    y1: float,
    z0: float,
    z1: float,
    front: int,
    handle: int,
    gap: float = 0.008,
) -> None:
    """A grid of drawer/door fronts on the face x = x_face (protruding 8 mm) with small handles."""
    hy, hz = (y1 - y0) / rows, (z1 - z0) / cols
    for r in range(rows):
        for c in range(cols):
            ya, yb = y0 + r * hy + gap, y0 + (r + 1) * hy - gap
            za, zb = z0 + c * hz + gap, z0 + (c + 1) * hz - gap
            b.box((x_face - 0.002, ya, za), (x_face + 0.008, yb, zb), front)
            yc, zc = (ya + yb) / 2, (za + zb) / 2
            hw = min(0.06, 0.3 * (zb - za))
            b.box((x_face + 0.008, yc - 0.008, zc - hw), (x_face + 0.022, yc + 0.008, zc + hw), handle)


def legs(b: MeshBuilder, x: float, z: float, y_top: float, thick: float, mat: int, inset: float = 0.0) -> None:
    """Four vertical square legs under a top of half-size (x, z), from y = 0 to y_top."""
    for sx in (-1.0, 1.0):
        for sz in (-1.0, 1.0):
            cx, cz = sx * (x - inset - thick / 2), sz * (z - inset - thick / 2)
            b.box((cx - thick / 2, 0.0, cz - thick / 2), (cx + thick / 2, y_top, cz + thick / 2), mat)


def open_vessel(
    b: MeshBuilder,
    x: float,
    h: float,
    r_bottom: float,
    r_top: float,
    outer: int,
    inner: int,
    floor_mat: int | None = None,
    wall: float = 0.08,
    floor_y: float = 0.15,
    seg: int = 16,
) -> None:
    """An open container standing on y = 0 at (x, 0): outer wall with a bottom, a rim, an inner
    wall down to an inner floor at floor_y * h (floor_mat: e.g. a drink), so it looks hollow."""
    ri_top, ri_bot = r_top * (1 - wall), r_bottom * (1 - wall) + (r_top - r_bottom) * floor_y * (1 - wall)
    b.cylinder((x, h / 2, 0.0), "y", h, r_bottom, r_top, outer, seg=seg, caps=False)
    b.cylinder((x, 0.001, 0.0), "y", 0.002, r_bottom, r_bottom, outer, seg=seg)
    b.cylinder((x, h - 0.0005, 0.0), "y", 0.001, ri_top, r_top, outer, seg=seg, caps=False)  # rim ring
    y0 = floor_y * h
    b.cylinder((x, (y0 + h) / 2, 0.0), "y", h - y0, ri_bot, ri_top, inner, seg=seg, caps=False)
    b.cylinder((x, y0 + 0.0005, 0.0), "y", 0.001, ri_bot, ri_bot, inner if floor_mat is None else floor_mat, seg=seg)

"""Tabletop composites (Objectron-like close-ups). Same frame and contract as composites_street."""

from __future__ import annotations

import numpy as np

from . import materials as mt
from . import textures as tx
from .materials import Materials
from .mesh import MeshBuilder, rot_y, rot_z
from .parts import bar, open_vessel


def build_cup(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Mug: hollow cylinder with a drink inside and a handle of three bars on the +x side."""
    l, h, w = size
    body = m.add(mt.pick(rng, mt.BRIGHT + [(0.9, 0.9, 0.88)]), tx.BLOTCH, 0.05, 4.0)
    drink = m.add(mt.jitter(rng, (0.12, 0.06, 0.03)))
    rad = w / 2
    cx = -l / 2 + rad
    open_vessel(b, cx, h, rad, rad, body, body, drink, wall=0.08, floor_y=rng.uniform(0.4, 0.85), seg=18)
    x_in, x_out, t = cx + 0.9 * rad, l / 2, 0.011
    y_lo, y_hi = 0.22 * h, 0.8 * h
    bar(b, (x_in, y_hi, 0.0), (x_out, y_hi, 0.0), t, body)
    bar(b, (x_out - t / 2, y_hi + t / 2, 0.0), (x_out - t / 2, y_lo - t / 2, 0.0), t, body)
    bar(b, (x_out, y_lo, 0.0), (x_in, y_lo, 0.0), t, body)


def build_bottle(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Body, shoulder, neck and cap of revolution, with a printed label band."""
    l, h, w = size
    glassy = m.add(mt.pick(rng, [(0.05, 0.2, 0.08), (0.25, 0.12, 0.03), (0.5, 0.6, 0.7), (0.8, 0.8, 0.8)]))
    label = m.add(mt.pick(rng, mt.BRIGHT), tx.STRIPES, 0.5, 10.0)
    cap = m.add(mt.pick(rng, mt.BRIGHT))
    rad = min(l, w) / 2
    body_top, neck_y, neck_r = 0.6 * h, 0.82 * h, 0.33 * rad
    b.cylinder((0.0, body_top / 2, 0.0), "y", body_top, rad, rad, glassy, seg=16)
    b.cylinder((0.0, (body_top + neck_y) / 2, 0.0), "y", neck_y - body_top, rad, neck_r, glassy, seg=16, caps=False)
    b.cylinder((0.0, (neck_y + 0.94 * h) / 2, 0.0), "y", 0.94 * h - neck_y, neck_r, neck_r, glassy, seg=10, caps=False)
    b.cylinder((0.0, 0.97 * h, 0.0), "y", 0.06 * h, neck_r * 1.12, neck_r * 1.12, cap, seg=10)
    b.cylinder((0.0, 0.35 * h, 0.0), "y", 0.3 * h, rad * 1.012, rad * 1.012, label, seg=16, caps=False)


def build_laptop(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Base with a key grid, a lid opened past vertical at the back hinge, a lit screen."""
    l, h, w = size
    shell = m.add(mt.pick(rng, [(0.6, 0.6, 0.62), (0.05, 0.05, 0.05), (0.25, 0.25, 0.27)]))
    keys = m.add((0.08, 0.08, 0.08), tx.TILES, 0.5, 55.0)
    picture = m.add(mt.jitter(rng, (0.2, 0.3, 0.45), 0.4), tx.BLOTCH, 0.7, 8.0, flags=mt.EMISSIVE)
    base_t, lid_t = 0.016, 0.006
    b.box((-l / 2, 0.0, -w / 2), (l / 2, base_t, w / 2), shell)
    b.box((-l / 2 + 0.02, base_t, -w / 2 + 0.03), (0.1 * l, base_t + 0.001, w / 2 - 0.03), keys)
    angle = rng.uniform(0.15, 0.4)  # lid leans back from vertical by this (rad)
    lid_len = (h - base_t) / np.cos(angle)
    with b.frame(rot_z(angle), (-l / 2 + lid_t, base_t, 0.0)):
        b.box((-lid_t, 0.0, -w / 2), (0.0, lid_len, w / 2), shell)
        b.box((0.0, 0.012, -w / 2 + 0.012), (0.002, lid_len - 0.012, w / 2 - 0.012), picture)


def build_books(b: MeshBuilder, size, rng, m: Materials) -> None:
    """A stack of 1-4 books, each a cover with a white page block, slightly turned against the others."""
    l, h, w = size
    n = int(np.clip(round(h / rng.uniform(0.022, 0.04)), 1, 4))
    thick = rng.dirichlet(np.ones(n) * 4) * h
    pages = m.add((0.88, 0.86, 0.8), tx.STRIPES, 0.08, 40.0)
    y = 0.0
    for k in range(n):
        cover = m.add(mt.pick(rng, mt.BRIGHT + mt.FABRIC), tx.BLOTCH, 0.1, 4.0)
        bl, bw = l * rng.uniform(0.8, 0.95), w * rng.uniform(0.8, 0.95)
        with b.frame(rot_y(rng.uniform(-0.12, 0.12)), (rng.uniform(-0.02, 0.02), y, rng.uniform(-0.015, 0.015))):
            t = thick[k]
            b.box((-bl / 2, 0.0, -bw / 2), (-bl / 2 + 0.004, t, bw / 2), cover)  # spine
            b.box((-bl / 2, 0.0, -bw / 2), (bl / 2, 0.0025, bw / 2), cover)
            b.box((-bl / 2, t - 0.0025, -bw / 2), (bl / 2, t, bw / 2), cover)
            b.box((-bl / 2 + 0.004, 0.0025, -bw / 2 + 0.003), (bl / 2 - 0.003, t - 0.0025, bw / 2 - 0.003), pages)
        y += thick[k]


def build_shoes(b: MeshBuilder, size, rng, m: Materials) -> None:
    """One shoe: sole with a heel, an upper that tapers from the ankle to a low rounded toe,
    a small dark opening at the back and laces on the instep."""
    l, h, w = size
    sole = m.add(mt.pick(rng, [(0.9, 0.9, 0.88), (0.03, 0.03, 0.03), (0.4, 0.25, 0.12)]))
    upper = m.add(mt.pick(rng, mt.BRIGHT + mt.CLOTHES), tx.FABRIC, 0.2, 30.0)
    dark, lace = m.add((0.02, 0.02, 0.02)), m.add((0.9, 0.9, 0.9), tx.STRIPES, 0.6, 60.0)
    st = 0.022
    b.tapered_box((-l / 2, 0.0, -0.45 * w), (l / 2, st, 0.45 * w), (-l / 2, -w / 2), (l / 2, w / 2), sole)
    ankle_x = -l / 2 + 0.3 * l
    b.tapered_box(
        (-l / 2 + 0.006, st, -0.44 * w),
        (ankle_x, h, 0.44 * w),
        (-l / 2 + 0.012, -0.36 * w),
        (ankle_x - 0.01, 0.36 * w),
        upper,
    )
    b.tapered_box(
        (ankle_x - 0.005, st, -0.46 * w),
        (0.25 * l, 0.62 * h, 0.46 * w),
        (ankle_x - 0.005, -0.38 * w),
        (0.2 * l, 0.38 * w),
        upper,
    )
    b.ellipsoid((0.25 * l, st, 0.0), (0.25 * l - 0.004, 0.42 * h, 0.46 * w), upper, seg=12, rings=6)
    b.ellipsoid((-l / 2 + 0.16 * l, h, 0.0), (0.12 * l, 0.002, 0.28 * w), dark, seg=10, rings=3)
    with b.frame(rot_z(-0.35), (ankle_x, 0.62 * h, 0.0)):
        b.box((0.0, -0.003, -0.22 * w), (0.28 * l, 0.006, 0.22 * w), lace)


def build_camera(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Body with a grip, viewfinder hump, lens barrel along +x, glass front, shutter button."""
    l, h, w = size
    body = m.add(mt.pick(rng, [(0.03, 0.03, 0.03), (0.6, 0.6, 0.62)]), tx.GRAIN, 0.1, 40.0)
    lens = m.add((0.06, 0.06, 0.065))
    glass, button = m.add((0.02, 0.03, 0.06)), m.add((0.5, 0.5, 0.5))
    bx1 = -l / 2 + 0.5 * l
    b.box((-l / 2, 0.0, -w / 2 + 0.02), (bx1, 0.78 * h, w / 2), body)
    b.box((-l / 2, 0.0, -w / 2), (bx1 + 0.02, 0.72 * h, -w / 2 + 0.03), body)
    b.tapered_box(
        (-l / 2 + 0.005, 0.78 * h, -0.18 * w),
        (bx1 - 0.015, h, 0.18 * w),
        (-l / 2 + 0.01, -0.12 * w),
        (bx1 - 0.04, 0.12 * w),
        body,
    )
    lr = min(0.33 * h, 0.25 * w)
    b.cylinder(
        ((bx1 + l / 2) / 2 - 0.002, 0.42 * h, 0.05 * w),
        "x",
        l / 2 - bx1 - 0.004,
        lr,
        lr * 0.95,
        lens,
        cap_mat=glass,
        seg=18,
    )
    b.box((bx1 - 0.01, 0.0, 0.05 * w - 0.6 * lr), (bx1 + 0.004, 0.42 * h + lr, 0.05 * w + 0.6 * lr), body)
    b.cylinder((-l / 2 + 0.25 * l, 0.8 * h, -w / 2 + 0.02), "y", 0.01, 0.006, 0.006, button, seg=8)


def build_cereal_box(b: MeshBuilder, size, rng, m: Materials) -> None:
    """A printed carton: exactly one cuboid."""
    l, h, w = size
    print_ = m.add(mt.pick(rng, mt.BRIGHT), tx.DASH, 0.6, float(rng.uniform(3, 8)))
    b.box((-l / 2, 0.0, -w / 2), (l / 2, h, w / 2), print_)


def build_bowl(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Open frustum widening upwards with a contrasting hollow inside, on a foot ring."""
    l, h, w = size
    outer = m.add(mt.pick(rng, mt.BRIGHT + [(0.9, 0.9, 0.88)]), tx.BLOTCH, 0.05, 4.0)
    inner = m.add(mt.jitter(rng, (0.85, 0.85, 0.82)))
    rad = min(l, w) / 2
    b.cylinder((0.0, 0.01, 0.0), "y", 0.02, 0.4 * rad, 0.4 * rad, outer, seg=16)
    with b.frame(None, (0.0, 0.02, 0.0)):
        open_vessel(b, 0.0, h - 0.02, 0.45 * rad, rad, outer, inner, wall=0.06, floor_y=0.2, seg=18)


def build_keyboard(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Slightly wedged slab with a key grid on top (front = the user side, +x)."""
    l, h, w = size
    case = m.add(mt.pick(rng, [(0.03, 0.03, 0.03), (0.8, 0.8, 0.8), (0.3, 0.3, 0.32)]))
    keys = m.add((0.12, 0.12, 0.12) if rng.random() < 0.6 else (0.85, 0.85, 0.85), tx.TILES, 0.5, 50.0)
    b.tapered_box((-l / 2, 0.0, -w / 2), (l / 2, 0.6 * h, w / 2), (-l / 2, -w / 2), (l / 2, w / 2), case)
    b.tapered_box(
        (-l / 2 + 0.01, 0.6 * h, -w / 2 + 0.01),
        (l / 2 - 0.01, h, w / 2 - 0.01),
        (-l / 2 + 0.01, -w / 2 + 0.01),
        (l / 2 - 0.03, w / 2 - 0.01),
        keys,
    )


def build_phone(b: MeshBuilder, size, rng, m: Materials) -> None:
    """Thin slab with a dark (sometimes lit) screen on top."""
    l, h, w = size
    case = m.add(mt.pick(rng, [(0.03, 0.03, 0.03), (0.7, 0.7, 0.72), (0.5, 0.1, 0.1), (0.1, 0.2, 0.4)]))
    lit = rng.random() < 0.4
    scr = m.add(
        (0.15, 0.2, 0.3) if lit else (0.01, 0.01, 0.015),
        tx.BLOTCH if lit else tx.FLAT,
        0.5,
        20.0,
        flags=mt.EMISSIVE if lit else 0,
    )
    b.box((-l / 2, 0.0, -w / 2), (l / 2, h - 0.0008, w / 2), case)
    b.box((-l / 2 + 0.004, h - 0.0008, -w / 2 + 0.003), (l / 2 - 0.004, h, w / 2 - 0.003), scr)

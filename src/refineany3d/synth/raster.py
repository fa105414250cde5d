"""Numba triangle rasteriser with a z-buffer, deferred Lambertian shading and coverage counting.

Conventions. Pixel (row i, column j) has its centre at image coordinates (x, y) = (j, i), as in
`Camera` (the image spans [0, W-1] x [0, H-1] on pixel centres). A pixel belongs to a triangle
when its centre is inside or on the triangle (all three edge functions >= 0 after orienting
the triangle), evaluated in float64 with the same expression in every pass: the main pass and
an object's alone (coverage) pass therefore agree pixel for pixel, so an object's visible
pixels are always a subset of its unoccluded pixels.

Depth. Screen-space barycentrics w are turned into perspective-correct ones by interpolating
1/z: 1/z(p) = sum w_k / z_k; the z-buffer stores 1/z (larger = nearer), and the depth map is
its inverse, the metric z (camera-frame, metres) of the nearest surface at the pixel centre.

Passes: `rasterize` (1/z, triangle id, perspective barycentrics per pixel), `shade` (colour of
each pixel's triangle: texture, two-sided Lambert from a sun and a point light, ambient, fog,
sky where no triangle), `finish` (exposure, gamma LUT, vignette, sensor noise -> uint8 BGR),
`coverage` (pixels an object covers when drawn alone, on any grid: stride > 1 for huge
silhouettes) and `object_stats` (per object visible count and tight pixel box).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .materials import EMISSIVE, RECEIVES_SHADOW


@njit(cache=True, inline="always")
def edge(ax, ay, bx, by, px, py):
    """Twice the signed area of (a, b, p); >= 0 when p is left of a->b (y down)."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@njit(cache=True)
def clip_near(verts, mats, objs, near):
    """Clip triangles (T, 3, D) (first 3 attributes = camera-frame xyz) against z = near.

    Every attribute is interpolated linearly along the clipped edges (exact for positions, and
    for the other attributes it is the same interpolation the 3D surface has). Returns the
    kept and split triangles, their materials and object ids."""
    T, _, D = verts.shape
    out = np.empty((2 * T, 3, D))
    out_m = np.empty(2 * T, np.int32)
    out_o = np.empty(2 * T, np.int32)
    poly = np.empty((4, D))
    n_out = 0
    for t in range(T):
        n = 0
        for k in range(3):
            a, b = verts[t, k], verts[t, (k + 1) % 3]
            ina, inb = a[2] > near, b[2] > near
            if ina:
                poly[n] = a
                n += 1
            if ina != inb:
                s = (near - a[2]) / (b[2] - a[2])
                poly[n] = a + s * (b - a)
                poly[n, 2] = near
                n += 1
        for k in range(1, n - 1):
            out[n_out, 0], out[n_out, 1], out[n_out, 2] = poly[0], poly[k], poly[k + 1]
            out_m[n_out], out_o[n_out] = mats[t], objs[t]
            n_out += 1
    return out[:n_out], out_m[:n_out], out_o[:n_out]


@njit(cache=True)
def project(verts, fx, fy, cx, cy):
    """Pixel coordinates sx, sy (T, 3) and inverse depth iz (T, 3) of triangle vertices (all z > 0)."""
    T = verts.shape[0]
    sx, sy, iz = np.empty((T, 3)), np.empty((T, 3)), np.empty((T, 3))
    for t in range(T):
        for k in range(3):
            inv = 1.0 / verts[t, k, 2]
            sx[t, k] = fx * verts[t, k, 0] * inv + cx
            sy[t, k] = fy * verts[t, k, 1] * inv + cy
            iz[t, k] = inv
    return sx, sy, iz


@njit(cache=True)
def bounds(xs, lo, stride, n):
    """Inclusive grid index range [a, b] that can hold grid points lo + j*stride inside [min xs, max xs]
    (one cell of slack each side; the edge test decides)."""
    a = int(math.floor((min(xs[0], xs[1], xs[2]) - lo) / stride)) - 1
    b = int(math.ceil((max(xs[0], xs[1], xs[2]) - lo) / stride)) + 1
    return max(a, 0), min(b, n - 1)


@njit(cache=True, inline="always")
def row_span(x0, y0, x1, y1, x2, y2, py):
    """x-interval [lo, hi] where the horizontal line y = py crosses the triangle (lo > hi: misses)."""
    lo, hi = 1e300, -1e300
    for ax, ay, bx, by in ((x0, y0, x1, y1), (x1, y1, x2, y2), (x2, y2, x0, y0)):
        if (ay - py) * (by - py) <= 0.0:
            if ay == by:
                lo, hi = min(lo, ax, bx), max(hi, ax, bx)
            else:
                x = ax + (py - ay) * (bx - ax) / (by - ay)
                lo, hi = min(lo, x), max(hi, x)
    return lo, hi


@njit(cache=True, inline="always")
def span_indices(lo, hi, x_lo, stride, j0, j1):
    """Grid columns [a, b] that may be inside the span, with one cell of slack (the edge test decides)."""
    if lo > hi:
        return 1, 0
    a = int(math.floor((lo - x_lo) / stride)) - 1
    b = int(math.ceil((hi - x_lo) / stride)) + 1
    return max(a, j0), min(b, j1)


@njit(cache=True)
def rasterize(sx, sy, iz, H, W, invz, tid, bary):
    """Z-buffered rasterisation of all triangles into invz (H, W) (0 = empty), tid (H, W) (-1 = empty)
    and bary (H, W, 2) (perspective-correct barycentrics of vertices 1 and 2). Ties keep the first."""
    for t in range(sx.shape[0]):
        x0, x1, x2 = sx[t, 0], sx[t, 1], sx[t, 2]
        y0, y1, y2 = sy[t, 0], sy[t, 1], sy[t, 2]
        area = edge(x0, y0, x1, y1, x2, y2)
        if area == 0.0:
            continue
        sgn = 1.0 if area > 0 else -1.0
        inv_area = 1.0 / area
        j0, j1 = bounds(sx[t], 0.0, 1.0, W)
        i0, i1 = bounds(sy[t], 0.0, 1.0, H)
        for i in range(i0, i1 + 1):
            py = float(i)
            lo, hi = row_span(x0, y0, x1, y1, x2, y2, py)
            ja, jb = span_indices(lo, hi, 0.0, 1.0, j0, j1)
            for j in range(ja, jb + 1):
                px = float(j)
                e0 = edge(x1, y1, x2, y2, px, py)
                e1 = edge(x2, y2, x0, y0, px, py)
                e2 = edge(x0, y0, x1, y1, px, py)
                if e0 * sgn < 0.0 or e1 * sgn < 0.0 or e2 * sgn < 0.0:
                    continue
                w0, w1, w2 = e0 * inv_area, e1 * inv_area, e2 * inv_area
                zi = w0 * iz[t, 0] + w1 * iz[t, 1] + w2 * iz[t, 2]
                if zi > invz[i, j]:
                    invz[i, j] = zi
                    tid[i, j] = t
                    bary[i, j, 0] = w1 * iz[t, 1] / zi
                    bary[i, j, 1] = w2 * iz[t, 2] / zi


@njit(cache=True)
def coverage(sx, sy, t0, t1, x_lo, y_lo, stride, Hc, Wc):
    """Mask (Hc, Wc) of grid points (x_lo + j*stride, y_lo + i*stride) covered by triangles t0..t1-1,
    with the same inside test as `rasterize` (so at stride 1 it matches it pixel for pixel)."""
    mask = np.zeros((Hc, Wc), np.uint8)
    for t in range(t0, t1):
        x0, x1, x2 = sx[t, 0], sx[t, 1], sx[t, 2]
        y0, y1, y2 = sy[t, 0], sy[t, 1], sy[t, 2]
        area = edge(x0, y0, x1, y1, x2, y2)
        if area == 0.0:
            continue
        sgn = 1.0 if area > 0 else -1.0
        j0, j1 = bounds(sx[t], x_lo, stride, Wc)
        i0, i1 = bounds(sy[t], y_lo, stride, Hc)
        for i in range(i0, i1 + 1):
            py = y_lo + i * stride
            lo, hi = row_span(x0, y0, x1, y1, x2, y2, py)
            ja, jb = span_indices(lo, hi, x_lo, stride, j0, j1)
            for j in range(ja, jb + 1):
                px = x_lo + j * stride
                if (
                    edge(x1, y1, x2, y2, px, py) * sgn >= 0.0
                    and edge(x2, y2, x0, y0, px, py) * sgn >= 0.0
                    and edge(x0, y0, x1, y1, px, py) * sgn >= 0.0
                ):
                    mask[i, j] = 1
    return mask


@njit(cache=True)
def object_stats(tid, tri_obj, n_obj):
    """Per object: visible pixel count (n,) and tight pixel box x1, y1, x2, y2 (n, 4) (-1 when none)."""
    count = np.zeros(n_obj, np.int64)
    box = np.full((n_obj, 4), -1, np.int64)
    H, W = tid.shape
    for i in range(H):
        for j in range(W):
            t = tid[i, j]
            if t < 0:
                continue
            o = tri_obj[t]
            if o < 0:
                continue
            if count[o] == 0:
                box[o, 0], box[o, 1], box[o, 2], box[o, 3] = j, i, j, i
            else:
                box[o, 0], box[o, 2] = min(box[o, 0], j), max(box[o, 2], j)
                box[o, 1], box[o, 3] = min(box[o, 1], i), max(box[o, 3], i)
            count[o] += 1
    return count, box


@njit(cache=True)
def sample_texture(tex, level, u, v):
    """Bilinear, wrapping sample of texture tile `tex` (LEVELS, S, S) at (u, v) in tile units."""
    S = tex.shape[1]  # a power of two
    mask = S - 1
    fu, fv = u * S - 0.5, v * S - 0.5
    iu, iv = math.floor(fu), math.floor(fv)
    au, av = fu - iu, fv - iv
    i0, j0 = int(iv) & mask, int(iu) & mask
    i1, j1 = (i0 + 1) & mask, (j0 + 1) & mask
    t = tex[level]
    return (1 - av) * ((1 - au) * t[i0, j0] + au * t[i0, j1]) + av * ((1 - au) * t[i1, j0] + au * t[i1, j1])


@njit(cache=True, fastmath=True)
def shade(invz, tid, bary, verts, tri_mat, materials, textures, shadow, light, sky, Kinv, R_wc, fx, out):
    """Colour (linear RGB) of every pixel into out (H, W, 3).

    light (16,): ambient rgb, sun direction (camera frame, towards the light) xyz, sun rgb,
    point light position (camera frame) xyz, point rgb, point falloff distance d0.
    sky (8,): horizon rgb, zenith rgb, fog distance (metres, <= 0 = no fog), cloud amount.
    Shading is two-sided (normals are flipped towards the camera), so winding never matters."""
    H, W = tid.shape
    S = textures.shape[2]
    a = np.empty(verts.shape[2])  # interpolated attributes of the current pixel
    inv_d0_2 = 1.0 / (light[15] * light[15])
    inv_fog = 0.0 if sky[6] <= 0 else 1.0 / sky[6]
    for i in range(H):
        for j in range(W):
            t = tid[i, j]
            if t < 0:
                sky_colour(i, j, sky, textures, Kinv, R_wc, out)
                continue
            b1, b2 = bary[i, j, 0], bary[i, j, 1]
            b0 = 1.0 - b1 - b2
            for q in range(a.shape[0]):
                a[q] = b0 * verts[t, 0, q] + b1 * verts[t, 1, q] + b2 * verts[t, 2, q]
            m = materials[tri_mat[t]]
            flags = int(m[6])
            scale = m[5]
            z = 1.0 / invz[i, j]
            footprint = z / fx * scale * S  # texels per pixel
            level = 0 if footprint < 1.5 else min(int(math.log2(footprint)), textures.shape[1] - 1)
            tval = sample_texture(textures[int(m[3])], level, a[6] * scale, a[7] * scale)
            mod = max(1.0 + m[4] * (2.0 * tval - 1.0), 0.0)
            if flags & EMISSIVE:
                for c in range(3):
                    out[i, j, c] = m[c] * mod
                continue
            nx, ny, nz = a[3], a[4], a[5]
            nn = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
            nx, ny, nz = nx / nn, ny / nn, nz / nn
            if nx * a[0] + ny * a[1] + nz * a[2] > 0.0:
                nx, ny, nz = -nx, -ny, -nz
            sun = max(nx * light[3] + ny * light[4] + nz * light[5], 0.0)
            lx, ly, lz = light[9] - a[0], light[10] - a[1], light[11] - a[2]
            d = math.sqrt(lx * lx + ly * ly + lz * lz) + 1e-9
            pt = max((nx * lx + ny * ly + nz * lz) / d, 0.0) / (1.0 + d * d * inv_d0_2)
            sh = shadow[i, j] if flags & RECEIVES_SHADOW else 1.0
            fog = 0.0 if inv_fog == 0.0 else 1.0 - math.exp(-z * inv_fog)
            for c in range(3):
                lit = light[c] * (0.55 + 0.45 * sh) + sh * (light[6 + c] * sun + light[12 + c] * pt)
                out[i, j, c] = (1.0 - fog) * m[c] * mod * lit + fog * sky[c]


@njit(cache=True)
def sky_colour(i, j, sky, textures, Kinv, R_wc, out):
    """Sky where no surface was drawn: horizon-to-zenith gradient by ray elevation, plus clouds
    (the blotch texture on a plane above the camera, fading towards the horizon)."""
    rx = Kinv[0, 0] * j + Kinv[0, 1] * i + Kinv[0, 2]
    ry = Kinv[1, 1] * i + Kinv[1, 2]
    wx = R_wc[0, 0] * rx + R_wc[0, 1] * ry + R_wc[0, 2]
    wy = R_wc[1, 0] * rx + R_wc[1, 1] * ry + R_wc[1, 2]  # world y is down
    wz = R_wc[2, 0] * rx + R_wc[2, 1] * ry + R_wc[2, 2]
    up = -wy / math.sqrt(wx * wx + wy * wy + wz * wz)
    g = math.sqrt(max(up, 0.0))
    cloud = 0.0
    if sky[7] > 0.0 and up > 0.0:
        h = max(-wy, 1e-3)
        tval = sample_texture(textures[2], 1, 0.08 * wx / h, 0.08 * wz / h)
        cloud = sky[7] * min(max((tval - 0.5) * 4.0, 0.0), 1.0) * min(up * 6.0, 1.0)
    white = 0.95 * max(sky[0], sky[1], sky[2])
    for c in range(3):
        base = (1.0 - g) * sky[c] + g * sky[3 + c]
        out[i, j, c] = base * (1.0 - cloud) + cloud * white


@njit(cache=True)
def contact_shadows(invz, tid, tri_mat, materials, Kinv, R_wc, cam_w, blobs, rects, shadow):
    """Soft darkening of ground-like pixels around each object's footprint (ambient occlusion /
    contact shadow). blobs (n, 7): centre x, z (world), half-length, half-width, yaw, softness,
    strength; rects (n, 4) int: pixel region x1, y1, x2, y2 to consider; shadow (H, W) *= factor."""
    for k in range(blobs.shape[0]):
        cxw, czw, hl, hw, yaw, soft, strength = blobs[k]
        c, s = math.cos(yaw), math.sin(yaw)
        for i in range(rects[k, 1], rects[k, 3] + 1):
            for j in range(rects[k, 0], rects[k, 2] + 1):
                t = tid[i, j]
                if t < 0 or not (int(materials[tri_mat[t], 6]) & RECEIVES_SHADOW):
                    continue
                z = 1.0 / invz[i, j]
                px = (Kinv[0, 0] * j + Kinv[0, 1] * i + Kinv[0, 2]) * z
                py = (Kinv[1, 1] * i + Kinv[1, 2]) * z
                wx = R_wc[0, 0] * px + R_wc[0, 1] * py + R_wc[0, 2] * z + cam_w[0]
                wz = R_wc[2, 0] * px + R_wc[2, 1] * py + R_wc[2, 2] * z + cam_w[2]
                dx, dz = wx - cxw, wz - czw
                along = c * dx - s * dz  # KITTI yaw: local x = (cos, 0, -sin) in world
                across = s * dx + c * dz
                ex, ez = max(abs(along) - hl, 0.0), max(abs(across) - hw, 0.0)
                d = math.sqrt(ex * ex + ez * ez)
                shadow[i, j] *= 1.0 - strength * math.exp(-((d / soft) ** 2))


@njit(cache=True, fastmath=True)
def finish(rgb, gain, lut, noise, off_i, off_j, sigma, vignette, out):
    """Exposure (per-channel gain), vignette, gamma through a 4096-entry LUT, additive sensor
    noise (a tile read at a per-image offset), to uint8 BGR out (H, W, 3)."""
    H, W = rgb.shape[:2]
    mask = noise.shape[0] - 1  # the noise tile side is a power of two
    cy, cx = (H - 1) / 2.0, (W - 1) / 2.0
    r2max = cx * cx + cy * cy
    g0, g1, g2 = gain[0] * 4095.0, gain[1] * 4095.0, gain[2] * 4095.0
    for i in range(H):
        ni = (i + off_i) & mask
        dy2 = (i - cy) * (i - cy)
        for j in range(W):
            nj = (j + off_j) & mask
            v = 1.0 - vignette * (dy2 + (j - cx) * (j - cx)) / r2max
            for c in range(3):
                g = g0 if c == 0 else (g1 if c == 1 else g2)
                k = min(max(int(rgb[i, j, c] * g * v), 0), 4095)
                y = lut[k] + sigma * noise[ni, nj, c]
                out[i, j, 2 - c] = min(max(int(y + 0.5), 0), 255)

"""Throughput of the exact IoU kernels on overlapping random rotated pairs.

`bench_iou(n_pairs, seed)` times, after a warm-up call that pays the numba JIT / cache load:
  * box3d_iou on an N x M block of rotated boxes (N = M = ceil(sqrt(n_pairs))),
  * box3d_iou_paired on n_pairs (a[i], b[i]) pairs,
  * kitti_3d_iou on an N x M block of KITTI boxes.
Boxes have sizes in [1, 2.5] and centres in a cube of side 0.5, so every pair overlaps (both
boxes contain a ball of radius 0.5 around centres less than 0.87 apart): no pair is rejected early.
Each timing is the best of `repeats` runs; the *_cpu_us_per_pair keys give the process CPU
time (all threads) per pair, which stays comparable when other jobs load the machine.
Run as a script to print one JSON line.
"""

from __future__ import annotations

import json
import math
import time

import numba
import numpy as np

from refineany3d.geometry.iou import box3d_iou, box3d_iou_paired, kitti_3d_iou

LOCAL_SIGNS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)  # (8, 3) in units of (L/2, H/2, W/2)


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform rotations (n, 3, 3) on SO(3), from normalised Gaussian quaternions."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def overlapping_corners(rng: np.random.Generator, n: int) -> np.ndarray:
    """Corners (n, 8, 3) of rotated boxes that all overlap each other."""
    centre = rng.uniform(-0.25, 0.25, size=(n, 3))  # (n, 3)
    dims = rng.uniform(1.0, 2.5, size=(n, 3))  # (n, 3) as (L, H, W)
    local = LOCAL_SIGNS[None] * dims[:, None, :] / 2  # (n, 8, 3)
    return np.einsum("nij,nkj->nki", random_rotations(rng, n), local) + centre[:, None, :]


def overlapping_kitti(rng: np.random.Generator, n: int) -> np.ndarray:
    """KITTI rows (n, 7) [x, y, z, h, w, l, ry] that all overlap each other."""
    xyz = rng.uniform(-0.25, 0.25, size=(n, 3)) + np.array([0.0, 1.0, 20.0])
    hwl = rng.uniform(1.0, 2.5, size=(n, 3))
    ry = rng.uniform(-np.pi, np.pi, size=(n, 1))
    return np.concatenate([xyz, hwl, ry], axis=1)


def best_time(fn, repeats: int) -> tuple[float, float]:
    """Best wall time and best process CPU time (all threads) of fn() over repeats runs.

    CPU time per pair stays meaningful when other jobs share the cores; wall time does not."""
    wall, cpu = math.inf, math.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def bench_iou(n_pairs: int = 200_000, seed: int = 0, repeats: int = 3) -> dict:
    """Pairs per second of box3d_iou (block), box3d_iou_paired and kitti_3d_iou (block)."""
    rng = np.random.default_rng(seed)
    side = max(1, math.ceil(math.sqrt(n_pairs)))
    a, b = overlapping_corners(rng, side), overlapping_corners(rng, side)  # (side, 8, 3)
    pa, pb = overlapping_corners(rng, n_pairs), overlapping_corners(rng, n_pairs)  # (n_pairs, 8, 3)
    ka, kb = overlapping_kitti(rng, side), overlapping_kitti(rng, side)  # (side, 7)
    t_warm = time.perf_counter()
    iou = box3d_iou(a, b)  # warm-up: JIT compile or cache load
    box3d_iou_paired(pa[:8], pb[:8])
    kitti_3d_iou(ka, kb)
    t_warm = time.perf_counter() - t_warm
    t_block, c_block = best_time(lambda: box3d_iou(a, b), repeats)
    t_paired, c_paired = best_time(lambda: box3d_iou_paired(pa, pb), repeats)
    t_kitti, c_kitti = best_time(lambda: kitti_3d_iou(ka, kb), repeats)
    n_block = side * side
    return {
        "iou3d_pairs_per_s": n_block / t_block,
        "iou3d_paired_pairs_per_s": n_pairs / t_paired,
        "kitti3d_pairs_per_s": n_block / t_kitti,
        "iou3d_cpu_us_per_pair": 1e6 * c_block / n_block,
        "iou3d_paired_cpu_us_per_pair": 1e6 * c_paired / n_pairs,
        "kitti3d_cpu_us_per_pair": 1e6 * c_kitti / n_block,
        "n_pairs": n_block,
        "overlap_fraction": float(np.mean(iou > 0)),
        "warmup_s": t_warm,
        "threads": numba.get_num_threads(),
    }


if __name__ == "__main__":
    print(json.dumps(bench_iou()))

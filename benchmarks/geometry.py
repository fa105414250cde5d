"""Geometry throughput: exact 3D IoU pairs/s (benchmarks/bench_iou.py) and corner + projection
boxes/s (cuboid_corners + corners_batch_project + envelope, vectorised). Prints one JSON line
and writes metrics/bench_geometry.json.

    .venv/bin/python benchmarks/geometry.py [--pairs 200000] [--boxes 1000000]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_iou import bench_iou, random_rotations  # noqa: E402

from refineany3d.geometry import corners_batch_project, cuboid_corners  # noqa: E402
from refineany3d.io.atomic import atomic_write_json  # noqa: E402


def bench_projection(n_boxes: int, seed: int = 0, repeats: int = 3) -> float:
    """Boxes/s for corners (N, 8, 3) -> pixels (N, 8, 2) -> envelopes (N, 4), boxes in front."""
    rng = np.random.default_rng(seed)
    center = rng.uniform([-10, -2, 5], [10, 2, 60], size=(n_boxes, 3))  # (N, 3)
    dims = rng.uniform(0.5, 5.0, size=(n_boxes, 3))  # (N, 3)
    R = random_rotations(rng, n_boxes)  # (N, 3, 3)
    K = np.array([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]])
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        uv = corners_batch_project(cuboid_corners(center, dims, R), K)  # (N, 8, 2)
        env = np.concatenate([uv.min(1), uv.max(1)], axis=1)  # (N, 4)
        best = min(best, time.perf_counter() - t0)
    assert env.shape == (n_boxes, 4)
    return n_boxes / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=200_000)
    ap.add_argument("--boxes", type=int, default=1_000_000)
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_geometry.json"))
    args = ap.parse_args()
    result = {
        "benchmark": "geometry",
        **bench_iou(args.pairs, seed=0),
        "corners_project_boxes_per_s": round(bench_projection(args.boxes)),
        "n_boxes": args.boxes,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
    }
    atomic_write_json(args.out, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

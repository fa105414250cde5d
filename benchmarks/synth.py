"""Throughput of `refineany3d synth` at 640 x 480 on this machine's cores.

    python benchmarks/synth.py [--images 150] [--workers 2] [--width 640 --height 480] [--out metrics/bench_synth.json]

Renders `images` scenes (an equal share of street, room and tabletop, seeds as in a real run)
end to end: scene sampling, rasterisation, shading, annotation, JPEG + depth-PNG encoding and
atomic writes into a temporary folder, in `workers` processes. The clock starts after every
worker has loaded the numba kernels (one warm-up batch), as in a long run. Besides the
wall-clock rate it reports the CPU time per image (summed over the workers), so a number taken
on a busy machine can be told apart: cpu_images_per_s = workers / cpu seconds per image is the
rate the same work reaches on `workers` otherwise idle cores; load_avg_1min is the load during the run.
Prints one JSON line and writes it to --out.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2

from refineany3d.io import atomic_write_json
from refineany3d.synth.catalog import REGIMES
from refineany3d.synth.writer import Task, dataset_id, render_task, warm_up


def timed_task(task: Task) -> float:
    """Render one task; return the CPU seconds it took in this process."""
    t0 = time.process_time()
    render_task(task)
    return time.process_time() - t0


def init_worker() -> None:
    cv2.setNumThreads(1)
    warm_up()


def bench_tasks(n: int, width: int, height: int, root: str, offset: int = 0) -> list[Task]:
    """n tasks cycling through the regimes (train-split seeds, index offset + k)."""
    out = []
    for k in range(n):
        regime = REGIMES[k % len(REGIMES)]
        out.append(
            Task(
                regime,
                "train",
                "train",
                offset + k // len(REGIMES),
                dataset_id(regime, 0),
                1.0,
                width,
                height,
                0,
                root,
                "jpg",
                92,
            )
        )
    return out


def run(images: int, workers: int, width: int, height: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_synth_") as root:
        warm = bench_tasks(4 * workers, width, height, root, offset=100_000)
        tasks = bench_tasks(images, width, height, root)
        with mp.get_context("spawn").Pool(workers, initializer=init_worker) as pool:
            list(pool.imap(timed_task, warm, chunksize=1))
            load0 = os.getloadavg()[0]
            t0 = time.perf_counter()
            cpu = list(pool.imap(timed_task, tasks, chunksize=2))
            wall = time.perf_counter() - t0
            load1 = os.getloadavg()[0]
    cpu_per_image = sum(cpu) / len(cpu)
    return {
        "images_per_s": round(images / wall, 2),
        "width": width,
        "height": height,
        "images": images,
        "threads": workers,
        "wall_s": round(wall, 2),
        "cpu_ms_per_image": round(1e3 * cpu_per_image, 1),
        "cpu_images_per_s": round(workers / cpu_per_image, 2),
        "cores": os.cpu_count(),
        "load_avg_1min": round(max(load0, load1), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_synth.json"))
    args = ap.parse_args()
    if args.images < 1 or args.workers < 1:
        sys.exit("bench synth: --images and --workers must be >= 1")
    warm_up()  # compile / cache the kernels once, before the workers load them
    result = run(args.images, args.workers, args.width, args.height)
    print(json.dumps(result))
    atomic_write_json(args.out, result)


if __name__ == "__main__":
    main()

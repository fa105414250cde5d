"""Curation throughput: the geometric filter (annotations/s), perturb end to end (samples/s:
read image + crop + JPEG + write + 9 draws + parts + merge), and the Dask speed-up of the perturb
flow from 1 to 2 workers. One JSON line per benchmark, also metrics/bench_<name>.json
(bench_filter, bench_perturb, bench_perturb_dask). Data is synthetic and built here.

    .venv/bin/python benchmarks/curation.py [--only filter|perturb|dask] [--filter-n 200000]
        [--perturb-images 1500] [--per-image 2] [--image-ext jpg|png] [--dask-images 1200]

Targets (issue 4): filter >= 50,000 annotations/s (in-memory, vectorised rules), perturb >= 1,000
samples/s on 2 cores. The Dask number includes the LocalCluster start and Prefect's own
overhead; the default Prefect server is a temporary one started once per process (not timed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from refineany3d.categories import category_id  # noqa: E402
from refineany3d.config import FilterConfig, PerturbConfig  # noqa: E402
from refineany3d.curation.filter import (  # noqa: E402
    concat_columns,
    derived_columns,
    filter_columns,
    filter_files,
    first_failing_rule,
    flatten_dataset,
    kept_table,
    write_parquet,
)
from refineany3d.curation.perturb import run_perturb  # noqa: E402
from refineany3d.geometry import corners_batch_project, cuboid_corners, rotation_y  # noqa: E402
from refineany3d.io import Omni3DDataset, atomic_write_json, save_omni3d  # noqa: E402

W, H = 1242, 375
K = np.array([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])


def synthetic_annotations(n: int, n_images: int, seed: int = 0, in_view: bool = False) -> Omni3DDataset:
    """n KITTI-like car annotations on n_images images (dicts as the JSON reader returns them).

    Boxes, envelopes and metadata are random, so every filter rule fires on some of them;
    in_view keeps boxes mostly inside the image and large enough (for perturb inputs)."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(6, 25, n) if in_view else rng.uniform(3, 70, n)
    x = rng.uniform(-0.35, 0.35, n) * z if in_view else rng.uniform(-0.9, 0.9, n) * z
    center = np.stack([x, rng.uniform(1.0, 1.8, n), z], 1)  # (N, 3)
    dims = rng.uniform([1.5, 1.4, 3.5], [2.0, 1.8, 5.0], (n, 3))  # (N, 3) [w, h, l]
    R = rotation_y(rng.uniform(-np.pi, np.pi, n))  # (N, 3, 3)
    corners = cuboid_corners(center, dims, R)  # (N, 8, 3)
    uv = corners_batch_project(corners, K)  # (N, 8, 2)
    proj = np.concatenate([uv.min(1), uv.max(1)], 1)  # (N, 4)
    trunc = proj.copy()
    trunc[:, [0, 2]] = trunc[:, [0, 2]].clip(0, W - 1)
    trunc[:, [1, 3]] = trunc[:, [1, 3]].clip(0, H - 1)
    tight = trunc + rng.normal(0, 2.0, (n, 4))  # (N, 4) a labeller's box near the truncated envelope
    vis = np.ones(n) if in_view else rng.choice([1.0, 0.6, 0.3, -1.0], n, p=[0.6, 0.2, 0.15, 0.05])
    trn = np.zeros(n) if in_view else rng.choice([0.0, 0.0, 0.3, 0.6], n)
    cid = category_id("car")
    anns = [
        {
            "id": i,
            "image_id": i % n_images,
            "category_id": cid,
            "category_name": "car",
            "valid3D": True,
            "behind_camera": False,
            "truncation": float(trn[i]),
            "visibility": float(vis[i]),
            "center_cam": center[i].tolist(),
            "dimensions": dims[i].tolist(),
            "R_cam": R[i].tolist(),
            "bbox2D_proj": proj[i].tolist(),
            "bbox2D_trunc": trunc[i].tolist(),
            "bbox2D_tight": tight[i].tolist(),
        }
        for i in range(n)
    ]
    images = [
        {"id": j, "width": W, "height": H, "file_path": f"images/{j:06d}.png", "K": K.tolist()} for j in range(n_images)
    ]
    return Omni3DDataset(info={"name": "SynthBench", "split": "train"}, images=images, categories=[], annotations=anns)


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (pool / Dask worker processes)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_filter(n: int, tmp: Path) -> dict:
    """annotations/s: rules only (pre-flattened), flatten + rules (in memory), and from JSON (with the reader)."""
    cfg = FilterConfig()
    ds = synthetic_annotations(n, max(n // 8, 1))
    raw_index = np.arange(n)
    flat = flatten_dataset(ds, raw_index, "bench.json", "root")

    def rules_only() -> None:
        cols = dict(flat)
        derived_columns(cols, cfg)
        rule, _ = first_failing_rule(cols, cfg)
        kept_table(cols, rule < 0)

    t_rules = best_of(rules_only, 3)
    c0 = cpu_seconds()
    t_mem = best_of(
        lambda: filter_columns([(flatten_dataset(ds, raw_index, "bench.json", "root"), [], "SynthBench")], cfg), 3
    )
    cpu_mem = (cpu_seconds() - c0) / 3  # mean CPU s per run (load-independent)
    res = filter_columns([(concat_columns([flat]), [], "SynthBench")], cfg)
    n_json = min(n, 50_000)
    small = synthetic_annotations(n_json, max(n_json // 8, 1), seed=1)
    path = save_omni3d(small, tmp / "Omni3D" / "SynthBench_train.json")
    t_json = best_of(lambda: _filter_json_no_image_check(path, cfg), 1)
    return {
        "benchmark": "filter",
        "n_annotations": n,
        "kept_share": round(res.kept.num_rows / n, 4),
        "filter_annotations_per_s": round(n / t_mem),
        "filter_annotations_per_cpu_s": round(n / cpu_mem),
        "rules_only_annotations_per_s": round(n / t_rules),
        "from_json_with_reader_annotations_per_s": round(n_json / t_json),
        "n_json_annotations": n_json,
        "target_annotations_per_s": 50_000,
        "meets_target": n / t_mem >= 50_000,
    }


def _filter_json_no_image_check(path: Path, cfg: FilterConfig):
    """The JSON reader + flatten + rules, with image existence checks off (no images on disk here)."""
    from refineany3d.curation.filter import reader_rejects
    from refineany3d.io import load_omni3d

    ds = load_omni3d(path, image_root=None, on_error="skip")
    rejects, _ = reader_rejects(ds, "bench.json")
    return filter_columns(
        [(flatten_dataset(ds, np.arange(len(ds.annotations)), "bench.json", "root"), rejects, "SynthBench")], cfg
    )


def textured(rng: np.random.Generator) -> np.ndarray:
    """A (H, W, 3) picture with gradients and filled rectangles (compresses like a rendered scene)."""
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // (W - 1), yy * 255 // (H - 1), (xx + yy) % 256], -1).astype(np.uint8)
    for _ in range(30):
        x, y = int(rng.integers(0, W)), int(rng.integers(0, H))
        color = tuple(int(c) for c in rng.integers(0, 255, 3))
        cv2.rectangle(img, (x, y), (x + int(rng.integers(10, 200)), y + int(rng.integers(10, 120))), color, -1)
    return img


def perturb_input(tmp: Path, n_images: int, per_image: int, seed: int = 2, ext: str = "jpg") -> tuple[Path, int]:
    """Images on disk (1242 x 375, .jpg like the embedded dataset or .png like KITTI) and their
    annotations, through the real filter."""
    root = tmp / f"omni3d_{n_images}_{ext}"
    ds = synthetic_annotations(n_images * per_image, n_images, seed=seed, in_view=True)
    rng = np.random.default_rng(seed)
    for im in ds.images:
        im["file_path"] = im["file_path"].replace(".png", f".{ext}")
        path = root / im["file_path"]
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), textured(rng), [cv2.IMWRITE_JPEG_QUALITY, 95] if ext == "jpg" else [])
    json_path = save_omni3d(ds, root / "Omni3D" / "SynthBench_train.json")
    kept = filter_files([json_path], root, FilterConfig()).kept
    return write_parquet(kept, tmp / f"annotations_{n_images}_{ext}.parquet"), kept.num_rows


def bench_perturb(tmp: Path, n_images: int, per_image: int, ext: str) -> dict:
    inp, n_ann = perturb_input(tmp, n_images, per_image, ext=ext)
    out: dict = {
        "benchmark": "perturb",
        "n_annotations": n_ann,
        "annotations_per_image": per_image,
        "image_size": [W, H],
        "image_format": ext,
        "cpu_count": os.cpu_count(),
    }
    for name, cfg in (
        ("workers1", PerturbConfig(workers=1, shard_size=64)),
        ("workers2", PerturbConfig(workers=2, shard_size=64)),
        ("workers2_render_samples", PerturbConfig(workers=2, shard_size=64, render_samples=True)),
    ):
        o = tmp / f"perturb_{name}"
        t0, c0 = time.perf_counter(), cpu_seconds()
        m = run_perturb(
            inp, o / "crops", o / "samples.parquet", o / "rejects.parquet", o / "dist.json", None, cfg, progress=False
        )
        dt, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        out[f"samples_per_s_{name}"] = round(m["n_samples"] / dt)
        out[f"samples_per_cpu_s_{name}"] = round(m["n_samples"] / cpu)
        out["n_samples"] = m["n_samples"]
    out.update(target_samples_per_s=1000, meets_target=out["samples_per_s_workers2"] >= 1000)
    return out


def bench_dask(tmp: Path, n_images: int, per_image: int) -> dict:
    """perturb_flow on a Dask LocalCluster (processes) with 1 and 2 workers; wall incl. cluster start."""
    (tmp / "prefect_home").mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("PREFECT_HOME", str(tmp / "prefect_home"))
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "ERROR")
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90")
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", str(tmp / "dask"))
    from flows.curation import perturb_flow

    inp, n_ann = perturb_input(tmp, n_images, per_image, seed=3)
    params = asdict(PerturbConfig(shard_size=128))
    warm, _ = perturb_input(tmp, 4, 2, seed=4)
    perturb_flow(
        str(warm),
        str(tmp / "warm" / "crops"),
        str(tmp / "warm" / "s.parquet"),
        str(tmp / "warm" / "r.parquet"),
        str(tmp / "warm" / "d.json"),
        None,
        params,
    )  # starts the temporary Prefect server (not timed)
    out: dict = {
        "benchmark": "perturb_dask",
        "n_annotations": n_ann,
        "shard_size": params["shard_size"],
        "cluster": "distributed.LocalCluster(processes=True, threads_per_worker=1)",
        "cpu_count": os.cpu_count(),
    }
    for n_workers in (1, 2):
        o = tmp / f"dask{n_workers}"
        t0, c0 = time.perf_counter(), cpu_seconds()
        m = perturb_flow(
            str(inp),
            str(o / "crops"),
            str(o / "s.parquet"),
            str(o / "r.parquet"),
            str(o / "d.json"),
            None,
            params,
            task_runner="dask",
            n_workers=n_workers,
            processes=True,
        )
        dt = time.perf_counter() - t0
        out[f"wall_s_{n_workers}_workers"] = round(dt, 2)
        out[f"cpu_s_{n_workers}_workers"] = round(cpu_seconds() - c0, 2)
        out[f"samples_per_s_{n_workers}_workers"] = round(m["n_samples"] / dt)
        out[f"distinct_workers_used_{n_workers}"] = len({s["worker"] for s in m["shards"]})
        out["n_samples"] = m["n_samples"]
    out["speedup_1_to_2_workers"] = round(out["wall_s_1_workers"] / out["wall_s_2_workers"], 2)
    return out


def emit(result: dict, name: str) -> None:
    # other processes on the machine distort wall-clock numbers: record the load next to them
    result = {**result, "machine": platform.machine(), "loadavg_1m_at_end": round(os.getloadavg()[0], 2)}
    atomic_write_json(REPO / "metrics" / f"bench_{name}.json", result, indent=2)
    print(json.dumps(result), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", choices=["filter", "perturb", "dask"], default=None)
    ap.add_argument("--filter-n", type=int, default=200_000)
    ap.add_argument("--perturb-images", type=int, default=1500)
    ap.add_argument("--per-image", type=int, default=2, help="annotations per image before the filter")
    ap.add_argument("--image-ext", choices=["jpg", "png"], default="jpg")
    ap.add_argument("--dask-images", type=int, default=1200)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_curation_") as d:
        tmp = Path(d)
        if args.only in (None, "filter"):
            emit(bench_filter(args.filter_n, tmp / "filter"), "filter")
        if args.only in (None, "perturb"):
            emit(bench_perturb(tmp / "perturb", args.perturb_images, args.per_image, args.image_ext), "perturb")
        if args.only in (None, "dask"):
            emit(bench_dask(tmp / "dask", args.dask_images, args.per_image), "perturb_dask")


if __name__ == "__main__":
    main()

"""Evaluator speed: Omni3D AP3D on 10,000 GT x 10,000 predictions (target <= 10 s on 2 cores), and
the KITTI evaluator on a KITTI-val-sized result folder. Prints one JSON line and writes
metrics/bench_eval.json.

    .venv/bin/python benchmarks/eval.py [--gt 10000] [--pred 10000] [--kitti-frames 3769]

The Omni3D case: two dataset JSONs (an outdoor one with 5 classes, an indoor one named SUNRGBD
so the proximity rule runs, 8 classes), 10 GT per image, predictions = noisy copies of most GT
plus false positives, scores in [0, 1). Timed: loading both GT files and the results file and
evaluating (`evaluate_omni3d_files`, as the CLI does), and the evaluation alone, each after a
warm-up run on a tiny case that pays numba's JIT / cache load. Wall and CPU seconds are both
reported: on a shared machine the wall time includes waiting for a core.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from refineany3d.categories import category_id
from refineany3d.eval.kitti import evaluate_kitti_folders
from refineany3d.eval.omni3d import evaluate_omni3d, evaluate_omni3d_files
from refineany3d.geometry import Box3D, rotation_y
from refineany3d.io import Omni3DDataset, load_omni3d, load_results, save_omni3d, save_results
from refineany3d.io.atomic import atomic_write_json

K = [[700.0, 0.0, 640.0], [0.0, 700.0, 360.0], [0.0, 0.0, 1.0]]
OUTDOOR = ("car", "pedestrian", "cyclist", "van", "truck")
INDOOR = ("chair", "table", "sofa", "bed", "lamp", "cabinet", "shelves", "door")


def make_box(rng, z_max):
    center = np.array([rng.uniform(-8, 8), rng.uniform(-1, 2), rng.uniform(2.0, z_max)])
    return Box3D(center, rng.uniform(0.5, 4.0, 3), rotation_y(rng.uniform(-np.pi, np.pi)))


def box2d(rng):
    x, y = rng.uniform(0, 1100), rng.uniform(0, 600)
    return [x, y, x + rng.uniform(50, 180), y + rng.uniform(50, 120)]


def annotation(aid, img, name, box, b2d):
    return {
        "id": aid,
        "image_id": img,
        "category_id": category_id(name),
        "category_name": name,
        "valid3D": True,
        "behind_camera": False,
        **box.to_json(),
        "bbox2D_tight": b2d,
        "bbox2D_proj": b2d,
        "bbox2D_trunc": b2d,
        "truncation": 0.0,
        "visibility": 1.0,
        "lidar_pts": -1,
        "segmentation_pts": -1,
        "depth_error": -1,
    }


def prediction(rng, img, name, box, b2d):
    noisy = Box3D(box.center + rng.normal(0, 0.25, 3), box.dims * rng.uniform(0.85, 1.15, 3), box.R)
    x1, y1, x2, y2 = (v + rng.normal(0, 8) for v in b2d)
    return {
        "image_id": img,
        "category_id": category_id(name),
        "category_name": name,
        "score": float(rng.uniform()),
        "bbox": [x1, y1, x2 - x1, y2 - y1],
        "bbox3D": noisy.corners().tolist(),
        "center_cam": noisy.center.tolist(),
        "dimensions": noisy.dims.tolist(),
        "pose": noisy.R.tolist(),
        "depth": noisy.depth,
    }


def make_dataset(rng, name, classes, n_images, first_image, first_ann, per_image, z_max, preds):
    images, anns = [], []
    for i in range(n_images):
        img = first_image + i
        images.append(
            {"id": img, "dataset_id": 0, "width": 1280, "height": 720, "K": K, "file_path": f"{name}/{i}.png"}
        )
        for _ in range(per_image):
            cls, box, b2d = str(rng.choice(classes)), make_box(rng, z_max), box2d(rng)
            anns.append(annotation(first_ann + len(anns), img, cls, box, b2d))
            if rng.uniform() < 0.8:
                preds.append(prediction(rng, img, cls, box, b2d))
    cats = [{"id": category_id(c), "name": c, "supercategory": ""} for c in classes]
    return Omni3DDataset(
        info={"id": 0, "name": name, "split": "test"}, images=images, categories=cats, annotations=anns
    )


def omni3d_case(n_gt: int, n_pred: int, seed: int = 0, per_image: int = 10):
    """(datasets, predictions) with n_gt GT and n_pred predictions (FPs fill up to n_pred)."""
    rng = np.random.default_rng(seed)
    preds: list[dict] = []
    n_img = max(1, n_gt // per_image // 2)
    out = make_dataset(rng, "Street", OUTDOOR, n_img, 1, 1, per_image, 70.0, preds)
    ind = make_dataset(rng, "SUNRGBD", INDOOR, n_img, 1 + n_img, 1 + n_img * per_image, per_image, 8.0, preds)
    while len(preds) < n_pred:
        ds = out if rng.uniform() < 0.5 else ind
        img = int(rng.integers(ds.images[0]["id"], ds.images[-1]["id"] + 1))
        cls = str(rng.choice(OUTDOOR if ds is out else INDOOR))
        preds.append(prediction(rng, img, cls, make_box(rng, 70.0), box2d(rng)))
    return [out, ind], preds[:n_pred]


def best_of(fn, repeats: int) -> tuple[float, float]:
    """(best wall seconds, CPU seconds of that run, all threads): on a shared machine the wall
    time includes waiting for the CPU, the CPU time does not."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
    return best


def bench_omni3d(n_gt: int, n_pred: int, repeats: int) -> dict:
    datasets, preds = omni3d_case(n_gt, n_pred)
    t0 = time.perf_counter()
    tiny, tiny_preds = omni3d_case(40, 40, seed=1, per_image=2)
    evaluate_omni3d(tiny, tiny_preds)
    warmup = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        gt_paths = [save_omni3d(ds, Path(tmp) / f"{ds.info['name']}_test.json") for ds in datasets]
        pred_path = save_results(preds, Path(tmp) / "pred.json")
        t_files = best_of(lambda: evaluate_omni3d_files(gt_paths, pred_path), repeats)
        loaded = [load_omni3d(p) for p in gt_paths]
        loaded_preds = load_results(pred_path)[0]
    t_eval = best_of(lambda: evaluate_omni3d(loaded, loaded_preds), repeats)
    result = evaluate_omni3d(loaded, loaded_preds)
    return {
        "omni3d_gt": sum(len(d.annotations) for d in datasets),
        "omni3d_pred": len(preds),
        "omni3d_load_and_eval_s": round(t_files[0], 3),
        "omni3d_load_and_eval_cpu_s": round(t_files[1], 3),
        "omni3d_eval_s": round(t_eval[0], 3),
        "omni3d_eval_cpu_s": round(t_eval[1], 3),
        "omni3d_warmup_s": round(warmup, 3),
        "omni3d_AP3D": round(result["overall"]["AP3D"], 3),
        "omni3d_target_s": 10.0,
        "omni3d_within_target": t_files[0] <= 10.0,
    }


def bench_kitti(n_frames: int) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "eval"))
    from kitti_parity_case import write_parity_case

    with tempfile.TemporaryDirectory() as tmp:
        write_parity_case(Path(tmp) / "warm", seed=1, n_frames=4)
        evaluate_kitti_folders(Path(tmp) / "warm" / "label_2", Path(tmp) / "warm" / "results")  # JIT / cache load
        write_parity_case(tmp, seed=0, n_frames=n_frames)
        t = best_of(lambda: evaluate_kitti_folders(Path(tmp) / "label_2", Path(tmp) / "results"), 1)
        n_gt = sum(1 for p in (Path(tmp) / "label_2").glob("*.txt") for _ in p.read_text().splitlines())
        n_dt = sum(1 for p in (Path(tmp) / "results").glob("*.txt") for _ in p.read_text().splitlines())
    return {
        "kitti_frames": n_frames,
        "kitti_gt_rows": n_gt,
        "kitti_result_rows": n_dt,
        "kitti_eval_s": round(t[0], 3),
        "kitti_eval_cpu_s": round(t[1], 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gt", type=int, default=10_000)
    ap.add_argument("--pred", type=int, default=10_000)
    ap.add_argument("--kitti-frames", type=int, default=3769, help="0 skips the KITTI timing")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_eval.json"))
    args = ap.parse_args()
    result = {"benchmark": "eval", **bench_omni3d(args.gt, args.pred, args.repeats)}
    if args.kitti_frames:
        result.update(bench_kitti(args.kitti_frames))
    result.update(threads=numba.get_num_threads(), cpu_count=os.cpu_count(), machine=platform.machine())
    atomic_write_json(args.out, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

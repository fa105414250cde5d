"""Refinement-loop speed per backend: ms per object for rendering (the shared render function),
for one batched decide call (batch >= 32), and for the whole loop (T_max = 2: render + decide +
move, all steps). Prints one JSON line and writes metrics/bench_refine.json.

    .venv/bin/python benchmarks/refine.py [--objects 256] [--batch 64] [--threads 2] [--dataset SynthStreet]
        [--backends fusion:models/fusion.json regressor:models/scene_regressor.json \
         gainhead:models/gain_head/seed0.json vgainhead:models/visual_head/seed0.json \
         vgainhead:models/visual_head/plans_seed0.json ...] [--update]

`--update` keeps the rows of --out's backends that this run does not measure (each row's `run` says
which run measured it, its `spec` what it ran), so a new model can be added without the others.

The objects are random boxes (cars, people, furniture sizes; 4-40 m) in front of a 1242x375
KITTI-like camera on a random-texture image, each with its fixed 336x336 crop, so the speed
does not depend on any dataset being present. The whole-loop time includes a scene-aware
backend's per-image preparation (the leave-one-out ground fit of scene fusion / regressor, 10
objects an image; `prepare_ms` is that part alone). The objects belong to `--dataset`: a
calibrated, moving sub-dataset, since a prior-only one (KITTI) never fits a plane and would time
nothing. A backend whose model file is missing is skipped and listed. The CPU is shared with other jobs while
this runs, so the numbers are noisy: the
best of `--repeats` runs is reported, with the process CPU time of that run beside the wall time
(`*_cpu_ms`: CPU seconds of all the process's threads per object, about threads x wall on an idle
machine; less sensitive to the other jobs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from refineany3d.geometry import Box3D, Camera, projected_envelope, rotation_y
from refineany3d.io.atomic import atomic_write_json
from refineany3d.refine.backends import make_decider, spec_model_path
from refineany3d.refine.loop import RefineObject, make_query, prepare_image, refine_objects
from refineany3d.render import CropTransform, crop_image

K = np.array([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])
W, H = 1242, 375
DEFAULT_BACKENDS = [
    "fusion:models/fusion.json",
    "regressor:models/scene_regressor.json",
    "gainhead:models/gain_head/seed0.json",
    "gainhead:models/gain_head/plans_seed0.json",
    "vgainhead:models/visual_head/seed0.json",
    "vgainhead:models/visual_head/plans_seed0.json",
    "models/decision.onnx",
    "models/decision_det.onnx",
    "models/decision_scene.onnx",
    "models/decision.int8.onnx",
    "models/decision",
    "geometric",
    "always-ok",
    "random",
]
PER_IMAGE = 10  # objects per "image" for a scene-aware backend's per-image preparation (the ground fit)


def random_objects(n: int, dataset: str, seed: int = 0) -> list[RefineObject]:
    """n objects with boxes in view standing near a ground plane 1.65 m below the camera, fixed
    crops from one random-texture image."""
    rng = np.random.default_rng(seed)
    image = cv2.GaussianBlur(rng.integers(0, 256, (H, W, 3), dtype=np.uint8), (5, 5), 0)
    cam = Camera(K, W, H)
    objs = []
    while len(objs) < n:
        z = rng.uniform(4, 40)
        dims = rng.uniform([0.5, 0.8, 0.5], [2.0, 2.0, 4.5])
        box = Box3D([rng.uniform(-0.4, 0.4) * z, 1.65 - dims[1] / 2, z], dims, rotation_y(rng.uniform(-np.pi, np.pi)))
        env = projected_envelope(box, cam)
        if env is None or box.is_behind(0.5):
            continue
        t = CropTransform.around_box(env)
        box = box.with_depth(z * float(np.exp(rng.normal(0.0, 0.07))))  # a detector's depth error
        objs.append(RefineObject(box, K, crop_image(image, t), t, env, "car", None, (W, H), score=0.9, dataset=dataset))
    return objs


def best_of(fn, repeats: int) -> tuple[float, float]:
    """(best wall seconds, process CPU seconds of that run): CPU time is less sensitive to other jobs."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
    return best


def bench_backend(decider, objs: list[RefineObject], batch: int, repeats: int) -> dict:
    n = len(objs)
    queries = [make_query(o, o.box) for o in objs]
    decider.decide(queries[:batch])  # warm-up (sessions, JIT)
    render = best_of(lambda: [make_query(o, o.box) for o in objs], repeats)
    decide = best_of(lambda: [decider.decide(queries[i : i + batch]) for i in range(0, n, batch)], repeats)
    results = []
    prep = best_of(lambda: [prepare_image(decider, objs[i : i + PER_IMAGE]) for i in range(0, n, PER_IMAGE)], repeats)

    def whole_loop():
        for i in range(0, n, PER_IMAGE):  # the scene fit of each image, for a backend that has one
            prepare_image(decider, objs[i : i + PER_IMAGE])
        results[:] = refine_objects(objs, decider, t_max=2)

    loop = best_of(whole_loop, repeats)
    ms = lambda t: round(1000 * t / n, 3)  # noqa: E731
    return {
        "render_ms": ms(render[0]),
        "decide_ms": ms(decide[0]),
        "prepare_ms": ms(prep[0]),
        "loop_ms": ms(loop[0]),
        "decide_cpu_ms": ms(decide[1]),
        "loop_cpu_ms": ms(loop[1]),
        "mean_calls": round(float(np.mean([r.n_calls for r in results])), 3),
        "moved_pct": round(
            100.0 * float(np.mean([abs(r.box.depth - o.box.depth) > 1e-9 for r, o in zip(results, objs)])), 1
        ),
    }


def row_name(name: str, spec: str, taken: dict) -> str:
    """The backend's name, or (when another row has it) the name with the model file and its folder,
    or the spec itself: two seeds or two trainings of one backend never share a row."""
    path = Path(spec.split(":", 1)[-1])
    for candidate in (name, f"{name} ({path.name})", f"{name} ({path.parent.name}/{path.name})"):
        if candidate not in taken:
            return candidate
    return spec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", type=int, default=256)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--backends", nargs="+", default=DEFAULT_BACKENDS)
    ap.add_argument("--dataset", default="SynthStreet", help="the objects' sub-dataset (a scene backend's calibration)")
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_refine.json"))
    ap.add_argument(
        "--update",
        action="store_true",
        help="keep the rows of --out's backends not run now (each row says which run measured it)",
    )
    args = ap.parse_args()
    if args.batch < 32:
        ap.error("--batch must be >= 32 (the latency target is stated at batch >= 32)")
    cv2.setNumThreads(1)
    objs = random_objects(args.objects, args.dataset)
    per_backend, skipped = {}, []
    run_id = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    for spec in args.backends:
        if spec not in ("geometric", "always-ok", "random", "oracle") and not spec_model_path(spec).exists():
            skipped.append(spec)
            continue
        decider = make_decider(spec, threads=args.threads)
        name = row_name(decider.name, spec, per_backend)
        per_backend[name] = {"spec": spec, **bench_backend(decider, objs, args.batch, args.repeats), "run": run_id}
    result = {
        "benchmark": "refine",
        "run": run_id,
        "objects": args.objects,
        "batch": args.batch,
        "threads": args.threads,
        "dataset": args.dataset,
        "objects_per_image": PER_IMAGE,
        "t_max": 2,
        "backends": per_backend,
        "skipped": skipped,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "note": "decision-cnn-* = the small CNN stand-in for the VLM; shared CPU, timings noisy (best of repeats)",
    }
    if args.update and args.out.is_file():
        old = json.loads(args.out.read_text())
        result["backends"] = {**old.get("backends", {}), **per_backend}
        result["skipped"] = [s for s in skipped if s not in {b.get("spec") for b in result["backends"].values()}]
    atomic_write_json(args.out, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

"""CoT stage throughput with the template stand-ins (target: >= 5,000 samples/s on 2 cores).

Builds a samples table with the data/samples.parquet columns (9 slots per annotation, one real
336 x 336 JPEG crop per annotation in a temporary folder), then times, best of --repeats:
  * compose_validate_per_s: TemplateComposer.compose + validate_cot only, one process (per-sample
    RNG included);
  * generate_1_worker_per_s / generate_per_s: `generate_cot` end to end in memory with 1 process /
    with `cot.workers` (default 2) forked processes: row parsing, one template caption per crop
    (JPEG decode + mean colour), draws, compose, validate, output tables and stats (the headline
    is generate_per_s; the two outputs are checked equal);
  * stage_per_s: `run_cot_stage` (workers as configured): + reading samples.parquet and writing the
    four outputs.
Wall-clock times, best of --repeats, and the CPU seconds (process + forked workers) of the generate
runs: on a machine shared with other jobs the wall rate understates what 2 free cores give, so the
JSON records the 1-minute load average next to both.
Prints one JSON line and writes metrics/bench_cot.json.

    .venv/bin/python benchmarks/cot.py [--annotations 2000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from refineany3d.actions import SLOTS, sample_ratio
from refineany3d.config import CotConfig
from refineany3d.curation.cot import (
    CotTarget,
    caption_request,
    compose_target_text,
    draw_framing,
    draw_recall_skipped,
    generate_cot,
    row_action,
    run_cot_stage,
    sample_rng,
    table_rows,
    validate_cot,
)
from refineany3d.curation.cot.templates import SIZE_RANGES, TemplateCaptioner, TemplateComposer
from refineany3d.geometry import Box3D, rotation_y
from refineany3d.io.atomic import atomic_write_json
from refineany3d.render import CropTransform

K = np.array([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])


def crop_picture(rng: np.random.Generator, size: int = 336) -> np.ndarray:
    """A photo-like crop: a smooth gradient, a few filled shapes, mild sensor noise."""
    yy, xx = np.mgrid[0:size, 0:size]
    base = rng.uniform(40, 200, 3)
    img = base + 40 * np.stack([np.sin(xx / 50 + c) * np.cos(yy / 70 - c) for c in range(3)], -1)
    for _ in range(6):
        x, y, w, h = (int(v) for v in rng.integers(0, size, 4))
        cv2.rectangle(img, (x, y), (x + w // 3, y + h // 3), tuple(float(c) for c in rng.uniform(0, 255, 3)), -1)
    return np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)  # (size, size, 3)


def build_samples(root: Path, n_ann: int, seed: int = 0) -> tuple[Path, Path]:
    """samples.parquet of n_ann x 9 rows over every category of the size table, and its crops."""
    rng = np.random.default_rng(seed)
    cats = sorted(SIZE_RANGES)
    crops = root / "crops"
    (crops / "00000").mkdir(parents=True)
    rows = []
    for a in range(n_ann):
        box = Box3D(
            [rng.uniform(-5, 5), rng.uniform(-1, 2), rng.uniform(5, 40)],
            rng.uniform(0.3, 4, 3),
            rotation_y(rng.uniform(-3, 3)),
        )
        crop_img = crop_picture(rng)
        cv2.imwrite(str(crops / "00000" / f"{a}.jpg"), crop_img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        uv = box.corners() @ K.T  # (8, 3)
        uv = uv[:, :2] / uv[:, 2:]
        crop = CropTransform.around_box([*uv.min(0), *uv.max(0)]).to_dict()
        for slot in SLOTS:
            r = sample_ratio(slot, rng)
            rows.append(
                {
                    "sample_id": f"{a}_{slot.index}",
                    "ann_id": a,
                    "r": r,
                    "delta_z": r * box.s_obj,
                    "target_direction": int(slot.action.direction),
                    "target_magnitude": int(slot.action.magnitude),
                    "target_tokens": slot.action.tokens,
                    "center_cam": box.shifted_depth(r * box.s_obj).center,
                    "gt_center_cam": box.center,
                    "dimensions": box.dims,
                    "R_cam": box.R.reshape(9),
                    "K": K.reshape(9),
                    "crop_path": f"00000/{a}.jpg",
                    **crop,
                    "category_name": cats[a % len(cats)],
                    "dataset": "KITTI" if a % 3 else "SUNRGBD",
                    "split": "train",
                }
            )
    path = root / "samples.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return path, crops


def cpu_seconds() -> float:
    """CPU time of this process plus its reaped children (the forked workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def best_of(fn, repeats: int) -> tuple[float, float]:
    """(best wall seconds, CPU seconds of that run)."""
    best, best_cpu = float("inf"), 0.0
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), cpu_seconds()
        fn()
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        if wall < best:
            best, best_cpu = wall, cpu
    return best, best_cpu


def compose_validate_all(targets: list[CotTarget], seed: int) -> None:
    comp = TemplateComposer()
    for t in targets:
        rng = sample_rng(seed, t.sample_id)
        draw_framing(rng, CotConfig().framing_weights), draw_recall_skipped(rng, 0.3)
        steps = comp.compose(t, 1, "", rng)
        assert not validate_cot(steps, compose_target_text(steps, t.action), t)


def make_targets(table: pa.Table, crops: Path, cfg: CotConfig) -> list[CotTarget]:
    out = []
    for row in table_rows(table):
        req = caption_request(row, crops)
        rng = sample_rng(cfg.seed, row["sample_id"])
        out.append(
            CotTarget(
                row["sample_id"],
                row["ann_id"],
                req.category,
                row_action(row),
                draw_framing(rng, cfg.framing_weights),
                draw_recall_skipped(rng, cfg.recall_skip),
                f"a grey {req.category} {req.viewpoint}",
                req.scene,
                req.viewpoint,
            )
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--annotations", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_cot.json"))
    args = ap.parse_args()
    cfg = CotConfig()
    with tempfile.TemporaryDirectory(prefix="bench-cot-") as tmp:
        root = Path(tmp)
        path, crops = build_samples(root, args.annotations)
        table = pq.read_table(path)
        n = table.num_rows
        targets = make_targets(table, crops, cfg)
        random.seed(0)
        t_cv, _ = best_of(lambda: compose_validate_all(targets, cfg.seed), args.repeats)
        results = {}

        def gen(c: CotConfig) -> None:
            results[c.workers] = generate_cot(table, c, TemplateCaptioner(), TemplateComposer(), crops, progress=False)

        t_gen1, cpu_gen1 = best_of(lambda: gen(replace(cfg, workers=1)), args.repeats)
        t_gen, cpu_gen = best_of(lambda: gen(cfg), args.repeats)
        res = results[cfg.workers]
        assert res.kept.num_rows == n, res.stats["reject_reasons"]
        assert res.kept.equals(results[1].kept)  # the process pool changes nothing but the speed
        out = root / "out"
        t_stage, _ = best_of(
            lambda: run_cot_stage(
                cfg,
                path,
                out / "cot.parquet",
                out / "rejects.parquet",
                out / "stats.json",
                out / "run.json",
                None,
                crops,
                progress=False,
            ),
            args.repeats,
        )
    result = {
        "benchmark": "cot",
        "backend": "template-standin + template-standin-captioner",
        "samples": n,
        "annotations": args.annotations,
        "compose_validate_per_s": round(n / t_cv),
        "generate_1_worker_per_s": round(n / t_gen1),
        "generate_per_s": round(n / t_gen),
        "stage_per_s": round(n / t_stage),
        "samples_per_s": round(n / t_gen),
        "target_per_s": 5000,
        "meets_target": n / t_gen >= 5000,
        "workers": cfg.workers,
        "generate_per_cpu_s_1_worker": round(n / cpu_gen1),
        "generate_per_cpu_s": round(n / cpu_gen),
        "cpu_count": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
        "distinct_cot_ratio": round(res.stats["distinct_cot_ratio"], 4),
    }
    atomic_write_json(args.out, result, indent=2)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

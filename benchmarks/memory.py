"""Peak memory of `refineany3d refine` and `refineany3d bench refine3d` with many boxes in ONE image
(issue 15: bounded memory). Prints one JSON line and writes metrics/bench_memory.json.

    .venv/bin/python benchmarks/memory.py [--boxes 5000] [--models geometric models/decision.onnx]

It writes a one-frame KITTI folder (1242x375 random-texture PNG, the KITTI P2, `--boxes` Car rows
4-60 m ahead on a 1.65 m ground), converts it with `convert kitti`, turns the rows into a
detector's results (depth x exp(N(0, 0.07)), score 0.9) with `convert kitti-results`, and runs
each command as its own child process; the peak resident set size of that child (os.wait4's
ru_maxrss) is reported per command. `bench refine3d` scores every annotation (7 samples each).
The target is a peak of <= 1 GB for 5,000 boxes, whatever the backend; a model file that is
missing is skipped and listed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from refineany3d.io.atomic import atomic_write_json

P2 = "P2: 721.5377 0 609.5593 44.85728 0 721.5377 172.854 0.2163791 0 0 1 0.002745884"
W, H = 1242, 375


def car_rows(n: int, seed: int) -> tuple[list[str], list[str]]:
    """n KITTI label rows of cars on the ground plane and the same rows as noisy detections."""
    rng = np.random.default_rng(seed)
    labels, dets = [], []
    while len(labels) < n:
        z = rng.uniform(4.0, 60.0)
        x = rng.uniform(-0.35, 0.35) * z
        ry = rng.uniform(-np.pi, np.pi)
        u = 721.5377 * x / z + 609.5593
        hw = 721.5377 * 1.0 / z
        v0, v1 = 172.854 + 721.5377 * 0.15 / z, 172.854 + 721.5377 * 1.65 / z
        box = [max(u - 2 * hw, 0.0), max(v0, 0.0), min(u + 2 * hw, W - 1.0), min(v1, H - 1.0)]
        if box[2] - box[0] < 4 or box[3] - box[1] < 4:
            continue
        loc = f"{x:.2f} 1.65 {z:.2f}"
        b2 = " ".join(f"{c:.2f}" for c in box)
        labels.append(f"Car 0.00 0 0.00 {b2} 1.50 1.60 3.90 {loc} {ry:.2f}")
        zd = z * float(np.exp(rng.normal(0.0, 0.07)))
        dets.append(f"Car 0.00 0 0.00 {b2} 1.50 1.60 3.90 {x * zd / z:.2f} 1.65 {zd:.2f} {ry:.2f} 0.9000")
    return labels, dets


def write_frame(root: Path, n: int, seed: int) -> None:
    labels, dets = car_rows(n, seed)
    tr = root / "kitti" / "training"
    for sub in ("image_2", "label_2", "calib"):
        (tr / sub).mkdir(parents=True, exist_ok=True)
    img = cv2.GaussianBlur(np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8), (5, 5), 0)
    cv2.imwrite(str(tr / "image_2" / "000000.png"), img)
    (tr / "calib" / "000000.txt").write_text(P2 + "\n")
    (tr / "label_2" / "000000.txt").write_text("\n".join(labels) + "\n")
    (root / "results").mkdir()
    (root / "results" / "000000.txt").write_text("\n".join(dets) + "\n")


def cli(*argv: str) -> list[str]:
    return [sys.executable, "-m", "refineany3d.cli", *argv]


def peak_rss(argv: list[str]) -> dict:
    """Run one child; its exit status, wall seconds and peak RSS (MB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    mb = usage.ru_maxrss / 1024.0  # Linux: kilobytes
    out = {"rc": proc.returncode, "seconds": round(time.perf_counter() - t0, 1), "peak_rss_mb": round(mb, 1)}
    if proc.returncode:
        out["stderr_tail"] = err[-400:]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--boxes", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models", nargs="+", default=["geometric", "models/decision.onnx"])
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_memory.json"))
    args = ap.parse_args()
    rows, skipped = {}, []
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        w = Path(tmp)
        write_frame(w, args.boxes, args.seed)
        ds, pred = w / "ds.json", w / "pred.json"
        for argv in (
            cli("convert", "kitti", str(w / "kitti"), "--out", str(ds)),
            cli("convert", "kitti-results", str(w / "results"), "--dataset", str(ds), "--out", str(pred)),
        ):
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
        n_ann = len(json.loads(ds.read_text())["annotations"])
        rows["baseline_import"] = peak_rss([sys.executable, "-c", "import refineany3d.cli, numpy, cv2, onnxruntime"])
        for model in args.models:
            if model not in ("geometric", "always-ok") and not Path(model).exists():
                skipped.append(model)
                continue
            rows[f"refine {model}"] = peak_rss(
                cli(
                    "refine",
                    "--pred",
                    str(pred),
                    "--dataset",
                    str(ds),
                    "--image-root",
                    str(w / "kitti"),
                    "--model",
                    model,
                    "--out",
                    str(w / f"out_{len(rows)}.json"),
                )
            )
            rows[f"bench refine3d {model}"] = peak_rss(
                cli(
                    "bench",
                    "refine3d",
                    "--dataset",
                    str(ds),
                    "--image-root",
                    str(w / "kitti"),
                    "--model",
                    model,
                    "--out",
                    str(w / f"bench_{len(rows)}.json"),
                )
            )
    worst = max(r["peak_rss_mb"] for k, r in rows.items() if k != "baseline_import")
    result = {
        "benchmark": "memory",
        "boxes_in_one_image": args.boxes,
        "annotations_converted": n_ann,
        "commands": rows,
        "skipped": skipped,
        "worst_peak_rss_mb": worst,
        "target_mb": 1024,
        "meets_target": bool(worst <= 1024 and all(r["rc"] == 0 for r in rows.values())),
        "cpu_count": os.cpu_count(),
    }
    atomic_write_json(args.out, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

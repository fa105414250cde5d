"""Benchmark: the smoke pipeline's wall time (`dvc repro` of every dvc.yaml stage with the smoke
profile params_smoke.yaml, from an empty scratch copy: the clean-clone case) with the time of
each stage, then the no-op `dvc repro` and `dvc status` (targets: smoke <= 300 s on 2 cores,
no-op <= 5 s). Prints one JSON line and writes metrics/bench_pipeline.json.

    python benchmarks/pipeline.py [--dir runs/bench_pipeline] [--noop-repeats 3] [--keep]

Numbers depend on the machine's load (reported as load_avg_1min); the scratch is deleted at the
end unless --keep.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flows.smoke import PROFILE, check_metrics, prepare, scratch_env  # noqa: E402
from refineany3d.io import atomic_write_json  # noqa: E402

STAGE_LINE = re.compile(r"^Running stage '([^']+)'")
SMOKE_TARGET_S, NOOP_TARGET_S = 300.0, 5.0


def dvc_cmd(*args: str) -> list[str]:
    exe = Path(sys.executable).parent / "dvc"
    return [str(exe) if exe.exists() else "dvc", *args]


def timed_repro(dest: Path) -> tuple[float, dict[str, float], str]:
    """`dvc repro` streamed: total seconds, seconds per stage (from its 'Running stage' lines), output."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        dvc_cmd("repro"), cwd=dest, env=scratch_env(dest), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    stages, current, started, lines = {}, None, t0, []
    for line in proc.stdout:
        lines.append(line)
        m = STAGE_LINE.match(line)
        if m:
            now = time.perf_counter()
            if current:
                stages[current] = round(now - started, 2)
            current, started = m.group(1), now
    rc = proc.wait()
    total = time.perf_counter() - t0
    if current:
        stages[current] = round(time.perf_counter() - started, 2)
    if rc != 0:
        raise SystemExit(f"bench pipeline: dvc repro failed (exit {rc}):\n{''.join(lines[-40:])}")
    return total, stages, "".join(lines)


def timed(dest: Path, *args: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(dvc_cmd(*args), cwd=dest, env=scratch_env(dest), check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dir", type=Path, default=REPO / "runs" / "bench_pipeline")
    ap.add_argument("--noop-repeats", type=int, default=3)
    ap.add_argument("--keep", action="store_true", help="keep the scratch copy")
    args = ap.parse_args()
    scratch = args.dir.resolve()
    dest = prepare(scratch, PROFILE, fresh=True)
    total, stages, _ = timed_repro(dest)
    problems = check_metrics(dest)
    noop = [timed(dest, "repro") for _ in range(args.noop_repeats)]
    status = [timed(dest, "status") for _ in range(args.noop_repeats)]
    result = {
        "benchmark": "pipeline",
        "profile": PROFILE.name,
        "stages": len(stages),
        "smoke_repro_s": round(total, 1),
        "stage_s": stages,
        "noop_repro_s_median": round(statistics.median(noop), 2),
        "noop_repro_s_max": round(max(noop), 2),
        "status_s_median": round(statistics.median(status), 2),
        "smoke_target_s": SMOKE_TARGET_S,
        "noop_target_s": NOOP_TARGET_S,
        "meets_smoke_target": total <= SMOKE_TARGET_S,
        "meets_noop_target": max(noop) <= NOOP_TARGET_S,
        "metrics_problems": problems,
        "cores": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(result))
    atomic_write_json(REPO / "metrics" / "bench_pipeline.json", result, indent=1)
    if not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Prefect orchestration of the stage `cot`: samples are cut into shards by annotation (all 9
samples of an annotation share one caption), each shard is one task (`run_cot_shard`) retried
with backoff when a remote backend stays unavailable, then one merge (`merge_cot_shards`) writes
the same outputs as `python -m stages.cot`. The remote answers are cached on disk (SQLite under
--cache), so a retried shard re-asks nothing it already got. Tasks only call library functions;
Prefect caching is off (DVC and the response cache own caching).

    python -m flows.cot --samples data/samples.parquet --crops data/crops --shards 8 --workers 4

Set PREFECT_HOME to a writable folder and PREFECT_SERVER_ANALYTICS_ENABLED=false
(../shared/docs/prefect_dvc_notes.md); each process without PREFECT_API_URL starts a temporary
Prefect server (about 6-8 s).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from flows.runners import make_task_runner
from refineany3d.config import CotConfig, Params, build_dataclass
from refineany3d.curation.cot import merge_cot_shards, run_cot_shard


def _cot_config(params: dict[str, Any] | None) -> CotConfig:
    return build_dataclass(CotConfig, dict(params or {}), "cot")


@task(retries=3, retry_delay_seconds=[10, 60, 300], cache_policy=NO_CACHE)
def cot_shard_task(
    params: dict[str, Any],
    samples: str,
    shard: int,
    n_shards: int,
    shard_dir: str,
    cache_dir: str | None,
    crops: str | None,
) -> str:
    """One shard (refineany3d.curation.cot.run_cot_shard). Retried: a server that stays down past the
    client's own retries fails the task; answers already received come from the cache on the retry."""
    return str(run_cot_shard(_cot_config(params), samples, shard, n_shards, shard_dir, cache_dir, crops))


@task(retries=1, retry_delay_seconds=2, cache_policy=NO_CACHE)
def cot_merge_task(
    params: dict[str, Any], samples: str, shard_dir: str, n_shards: int, out: str, rejects: str, metrics: str, run: str
) -> dict:
    """Merge the shards in input order (refineany3d.curation.cot.merge_cot_shards)."""
    return merge_cot_shards(_cot_config(params), samples, shard_dir, n_shards, out, rejects, metrics, run)


@flow(name="cot", validate_parameters=False)
def cot_flow(
    samples: str,
    crops: str | None,
    out: str,
    rejects: str,
    metrics: str,
    run: str,
    params: dict[str, Any] | None = None,
    shards: int = 4,
    shard_dir: str = "data/cot_shards",
    cache_dir: str | None = "data/cache/cot",
    workers: int = 2,
) -> dict:
    """Stage `cot` as a flow: `shards` shard tasks on a thread pool of `workers`, then the merge."""
    params = dict(params or {})
    runner = make_task_runner("threads", workers)
    return _cot_fan_out.with_options(task_runner=runner)(
        params, samples, crops, out, rejects, metrics, run, shards, shard_dir, cache_dir
    )


@flow(name="cot-shards", validate_parameters=False)
def _cot_fan_out(
    params: dict[str, Any],
    samples: str,
    crops: str | None,
    out: str,
    rejects: str,
    metrics: str,
    run: str,
    shards: int,
    shard_dir: str,
    cache_dir: str | None,
) -> dict:
    futures = [
        cot_shard_task.submit(params, str(samples), k, shards, str(shard_dir), cache_dir, crops) for k in range(shards)
    ]
    for f in futures:
        f.result()
    return cot_merge_task(params, str(samples), str(shard_dir), shards, str(out), str(rejects), str(metrics), str(run))


def main() -> None:
    ap = argparse.ArgumentParser(description="Run the cot stage as a Prefect flow (sharded, retried).")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", default="data/samples.parquet")
    ap.add_argument("--crops", default="data/crops")
    ap.add_argument("--out", default="data/cot.parquet")
    ap.add_argument("--rejects", default="data/rejects_cot.parquet")
    ap.add_argument("--metrics", default="metrics/cot_stats.json")
    ap.add_argument("--run", default="data/cot_run.json")
    ap.add_argument("--cache", default="data/cache/cot")
    ap.add_argument("--shard-dir", default="data/cot_shards")
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    params = asdict(Params.from_yaml(args.params).cot)
    s = cot_flow(
        args.samples,
        args.crops,
        args.out,
        args.rejects,
        args.metrics,
        args.run,
        params,
        args.shards,
        args.shard_dir,
        args.cache,
        args.workers,
    )
    print(
        json.dumps(
            {
                k: s[k]
                for k in ("records_in", "kept", "rejected", "composer_backend", "framing_shares", "recall_skip_rate")
            }
        )
    )


if __name__ == "__main__":
    main()

"""Prefect orchestration of the `semantic_filter` stage: one task per shard, then one merge.

The tasks wrap the library functions (`refineany3d.curation.semantic.judge_shard` /
`merge_shards`); the flow only fans out and collects. A shard is the set of images with
crc32(path) % num_shards == k (all annotations of an image share a shard). Shard tasks are
retried (`shard_retries`, delays `shard_retry_delay_s`: 5 s then 30 s): answers already received sit in the judge's
disk cache, so a retry asks only for what is missing (e.g. after the server went away). Shards
run on Prefect's thread-pool runner (each shard's OpenAI client has its own `concurrency`, so up
to num_shards x concurrency requests are in flight) or on a Dask cluster (prefect-dask: a new
LocalCluster, or an existing scheduler with --dask-address). Prefect caching is off (NO_CACHE):
DVC and the answer cache own caching. The output equals `python -m stages.semantic_filter`.

    python -m flows.semantic --params params.yaml --num-shards 4 [--runner dask --workers 2]

Set PREFECT_HOME to a writable folder and PREFECT_SERVER_ANALYTICS_ENABLED=false
(../shared/docs/prefect_dvc_notes.md); a process without PREFECT_API_URL starts a temporary
Prefect server (about 6-8 s).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from flows.runners import RUNNERS, make_task_runner
from refineany3d.config import SemanticFilterConfig, build_dataclass
from refineany3d.curation.semantic import Outputs, judge_shard, merge_shards


def _config(params: dict[str, Any]) -> SemanticFilterConfig:
    return build_dataclass(SemanticFilterConfig, dict(params), "semantic_filter")


@task(retries=2, retry_delay_seconds=[5, 30], cache_policy=NO_CACHE)
def judge_shard_task(
    params: dict[str, Any], annotations: str, shard_index: int, num_shards: int, shard_dir: str, base: str
) -> dict:
    """One shard (refineany3d.curation.semantic.judge_shard) -> shard_dir/{kept,rejects,stats}-k files."""
    return judge_shard(_config(params), annotations, shard_index, num_shards, shard_dir, base)


@task(retries=1, retry_delay_seconds=2, cache_policy=NO_CACHE)
def merge_task(
    params: dict[str, Any],
    annotations: str,
    shard_dir: str,
    num_shards: int,
    outputs: dict[str, str],
    base: str,
    geometric_retention: str | None,
) -> dict:
    """Shard files -> the stage outputs (refineany3d.curation.semantic.merge_shards)."""
    out = Outputs(**{k: Path(v) for k, v in outputs.items()})
    return merge_shards(_config(params), annotations, shard_dir, num_shards, out, base, geometric_retention)


@flow(name="semantic-filter", validate_parameters=False)
def semantic_filter_flow(
    params: dict[str, Any],
    annotations: str,
    num_shards: int,
    shard_dir: str,
    outputs: dict[str, str],
    base: str = ".",
    geometric_retention: str | None = None,
    shard_retries: int = 2,
    shard_retry_delay_s: list[float] | float = (5, 30),
) -> dict:
    """Fan the shards out on this flow's task runner, then merge. `params` is the params.yaml
    `semantic_filter` section; `outputs` maps Outputs fields (judged, rejects, metrics, run, examples) to paths."""
    delay = list(shard_retry_delay_s) if isinstance(shard_retry_delay_s, list | tuple) else shard_retry_delay_s
    shard = judge_shard_task.with_options(retries=shard_retries, retry_delay_seconds=delay)
    futures = [shard.submit(params, annotations, k, num_shards, shard_dir, base) for k in range(num_shards)]
    stats = [f.result() for f in futures]
    merged = merge_task(params, annotations, shard_dir, num_shards, outputs, base, geometric_retention)
    return {**merged, "shards": [{k: s[k] for k in ("shard_index", "records_in", "kept", "rejected")} for s in stats]}


def main(argv: list[str] | None = None) -> int:
    import yaml

    d = Outputs()
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--annotations", default="data/annotations.parquet")
    ap.add_argument("--num-shards", type=int, default=4)
    ap.add_argument("--shard-dir", default="data/semantic_shards")
    for name in ("judged", "rejects", "metrics", "run", "examples"):
        ap.add_argument(f"--{name}", default=str(getattr(d, name)))
    ap.add_argument("--geometric-retention", default=None)
    ap.add_argument("--runner", choices=RUNNERS, default="threads")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--dask-address", default=None)
    ap.add_argument("--shard-retries", type=int, default=2)
    args = ap.parse_args(argv)
    params = (yaml.safe_load(args.params.read_text()) or {}).get("semantic_filter", {})
    _config(params)  # fail on a bad params section before Prefect starts
    outputs = {k: getattr(args, k) for k in ("judged", "rejects", "metrics", "run", "examples")}
    runner = make_task_runner(args.runner, args.workers, args.dask_address)
    state = semantic_filter_flow.with_options(task_runner=runner)(
        params,
        args.annotations,
        args.num_shards,
        args.shard_dir,
        outputs,
        geometric_retention=args.geometric_retention,
        shard_retries=args.shard_retries,
        return_state=True,
    )
    if not state.is_completed():
        print(f"semantic_filter flow: {state.name}: {state.message}")
        return 1
    res = state.result()
    print(
        f"semantic_filter flow: {res['records_in']} in -> {res['kept']} kept, {res['rejected']} rejected "
        f"over {args.num_shards} shards; cache {res['cache']['hits']} hits / {res['cache']['misses']} asked"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

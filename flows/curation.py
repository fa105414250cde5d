"""Prefect orchestration of the curation stages `filter` and `perturb`.

The tasks wrap the library functions the DVC stages call (`refineany3d.curation.filter.run_filter`,
`refineany3d.curation.perturb.perturb_shard` / `finish`); the flows only plan, fan out and
collect. `perturb_flow` fans the shards out on Prefect's default thread-pool runner or on a Dask
cluster through prefect-dask's DaskTaskRunner: a new LocalCluster (`dask_address=None`) or an
existing scheduler (`dask_address="tcp://host:8786"`), so a shard runs wherever a worker is.
Shard outputs are written atomically with a manifest, so a retried or re-run flow skips finished
shards. Prefect caching is off (`NO_CACHE`): DVC / the shard manifests own caching.

    python -m flows.curation perturb --input data/judged.parquet --runner dask --workers 2

Set PREFECT_HOME to a writable folder and PREFECT_SERVER_ANALYTICS_ENABLED=false
(../shared/docs/prefect_dvc_notes.md); each process without PREFECT_API_URL starts a temporary
Prefect server (about 6-8 s).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pyarrow as pa
from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from flows.runners import RUNNERS, make_task_runner
from refineany3d.config import FilterConfig, Params, PerturbConfig, build_dataclass
from refineany3d.curation.filter import run_filter
from refineany3d.curation.perturb import finish, perturb_shard, plan_shards, read_input


def _perturb_config(params: dict[str, Any] | None) -> PerturbConfig:
    return build_dataclass(PerturbConfig, dict(params or {}), "perturb")


def _worker_address() -> str:
    """The Dask worker running the current task, or 'local' outside a Dask worker."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


@task(retries=1, retry_delay_seconds=2, cache_policy=NO_CACHE)
def filter_task(params: dict[str, Any], out: str, rejects_out: str, metrics_out: str, base: str = ".") -> dict:
    """Stage `filter` (refineany3d.curation.filter.run_filter): JSONs -> annotations/rejects/retention.

    Retried once: its outputs are written atomically, so a retry starts from a clean state."""
    cfg = build_dataclass(FilterConfig, dict(params), "filter")
    return run_filter(cfg, out, rejects_out, metrics_out, base=base, progress=False).retention


@task(retries=2, retry_delay_seconds=1, cache_policy=NO_CACHE)
def plan_task(input_path: str, shard_size: int) -> list[pa.Table]:
    """Read the kept annotations (ann_id order) and cut them into fixed-size shards."""
    return plan_shards(read_input(input_path), shard_size)


@task(retries=2, retry_delay_seconds=1, cache_policy=NO_CACHE)
def perturb_shard_task(shard_table: pa.Table, shard: int, crops_dir: str, params: dict[str, Any]) -> dict:
    """One perturb shard (refineany3d.curation.perturb.perturb_shard): crops + 9 samples per annotation.

    Retried twice; a shard whose manifest already matches is skipped, an unfinished one is redone."""
    summary = perturb_shard(shard_table, shard, crops_dir, _perturb_config(params))
    return {**summary, "worker": _worker_address()}


@task(retries=1, retry_delay_seconds=1, cache_policy=NO_CACHE)
def merge_task(
    n_annotations: int,
    n_shards: int,
    crops_dir: str,
    samples_out: str,
    rejects_out: str,
    metrics_out: str,
    plot_out: str | None,
    params: dict[str, Any],
) -> dict:
    """Merge the shard parts into samples.parquet + rejects; write the distribution and contact sheet."""
    return finish(
        n_annotations, n_shards, crops_dir, samples_out, rejects_out, metrics_out, plot_out, _perturb_config(params)
    )


@flow(name="perturb-shards", validate_parameters=False)
def perturb_shards_flow(input_path: str, crops_dir: str, params: dict[str, Any]) -> dict:
    """Plan the shards and fan them out on this (sub)flow's task runner; returns their summaries."""
    shard_size = _perturb_config(params).shard_size
    shards = plan_task(input_path, shard_size)
    futures = [perturb_shard_task.submit(t, k, crops_dir, params) for k, t in enumerate(shards)]
    summaries = [f.result() for f in futures]
    return {"n_annotations": sum(t.num_rows for t in shards), "n_shards": len(shards), "shards": summaries}


@flow(name="perturb", validate_parameters=False)
def perturb_flow(
    input_path: str,
    crops_dir: str,
    samples_out: str,
    rejects_out: str,
    metrics_out: str,
    plot_out: str | None = None,
    params: dict[str, Any] | None = None,
    task_runner: str = "threads",
    dask_address: str | None = None,
    n_workers: int = 2,
    processes: bool = True,
) -> dict:
    """Stage `perturb` as a flow: shards fan out on `task_runner` ("threads" | "dask"), then one merge.

    params is the params.yaml `perturb` section (dict); the output equals `python -m stages.perturb`."""
    params = dict(params or {})
    runner = make_task_runner(task_runner, n_workers, dask_address, processes)
    fan = perturb_shards_flow.with_options(task_runner=runner)(str(input_path), str(crops_dir), params)
    metrics = merge_task(
        fan["n_annotations"],
        fan["n_shards"],
        str(crops_dir),
        str(samples_out),
        str(rejects_out),
        str(metrics_out),
        None if plot_out is None else str(plot_out),
        params,
    )
    return {**metrics, "shards": fan["shards"], "shards_skipped": sum(s["skipped"] for s in fan["shards"])}


def main() -> None:
    ap = argparse.ArgumentParser(description="Run the perturb stage as a Prefect flow (default or Dask runner).")
    ap.add_argument("what", choices=["perturb"])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--input", default="data/judged.parquet")
    ap.add_argument("--crops", default="data/crops")
    ap.add_argument("--out", default="data/samples.parquet")
    ap.add_argument("--rejects", default="data/rejects_perturb.parquet")
    ap.add_argument("--metrics", default="metrics/perturb_distribution.json")
    ap.add_argument("--plot", default="plots/perturb_examples.png")
    ap.add_argument("--runner", choices=RUNNERS, default="threads")
    ap.add_argument("--dask-address", default=None)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    from dataclasses import asdict

    params = asdict(Params.from_yaml(args.params).perturb)
    m = perturb_flow(
        args.input,
        args.crops,
        args.out,
        args.rejects,
        args.metrics,
        args.plot,
        params,
        args.runner,
        args.dask_address,
        args.workers,
    )
    print(
        json.dumps(
            {k: m[k] for k in ("n_annotations_in", "n_samples", "n_sample_rejects", "n_shards", "shards_skipped")}
        )
    )


if __name__ == "__main__":
    main()

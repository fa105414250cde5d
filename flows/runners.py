"""The one task-runner factory of the flows: Prefect's thread pool, or Dask (a scheduler at an
address, else a new LocalCluster of single-threaded worker processes). One vocabulary everywhere:
`threads` | `dask` (params `flows.runner`, the flows' `--runner`)."""

from __future__ import annotations

RUNNERS = ("threads", "dask")


def make_task_runner(kind: str, workers: int = 2, dask_address: str | None = None, processes: bool = True):
    """A task runner of `kind` with `workers` workers (threads, or Dask worker processes)."""
    if kind not in RUNNERS:
        raise ValueError(f"task runner must be one of {RUNNERS}, got {kind!r}")
    if kind == "threads":
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=max(1, workers))
    from prefect_dask import DaskTaskRunner

    if dask_address:
        return DaskTaskRunner(address=dask_address)
    return DaskTaskRunner(
        cluster_class="distributed.LocalCluster",
        cluster_kwargs={
            "n_workers": workers,
            "threads_per_worker": 1,
            "processes": processes,
            "dashboard_address": None,
        },
    )

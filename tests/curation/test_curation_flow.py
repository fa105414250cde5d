"""flows.curation: the Prefect tasks wrap the library, the flow's output equals the DVC stage's,
on the default runner and on a real 2-worker Dask LocalCluster (prefect-dask), and it resumes."""

from __future__ import annotations

import inspect
import json
from dataclasses import asdict
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from refineany3d.config import FilterConfig, PerturbConfig
from refineany3d.curation.filter import run_filter
from refineany3d.curation.perturb import run_perturb

prefect = pytest.importorskip("prefect")
from prefect.testing.utilities import prefect_test_harness  # noqa: E402

from flows.curation import filter_task, merge_task, perturb_flow, perturb_shard_task, plan_task  # noqa: E402

PARAMS = asdict(PerturbConfig(shard_size=3, contact_sheet_objects=1))


@pytest.fixture(scope="module", autouse=True)
def harness():
    """A throw-away Prefect API + database for this module (PREFECT_HOME is a temp folder, see conftest)."""
    with prefect_test_harness(server_startup_timeout=60):
        yield


def outputs(base: Path) -> dict[str, str]:
    return {
        "crops_dir": str(base / "crops"),
        "samples_out": str(base / "samples.parquet"),
        "rejects_out": str(base / "rejects.parquet"),
        "metrics_out": str(base / "dist.json"),
    }


@pytest.fixture(scope="module")
def reference(kept_parquet, tmp_path_factory) -> Path:
    """The DVC stage's library function on the same input (no Prefect)."""
    base = tmp_path_factory.mktemp("reference")
    o = outputs(base)
    run_perturb(
        kept_parquet,
        o["crops_dir"],
        o["samples_out"],
        o["rejects_out"],
        o["metrics_out"],
        None,
        PerturbConfig(**PARAMS),
        progress=False,
    )
    return base


def assert_same_output(a: Path, b: Path) -> None:
    assert pq.read_table(a / "samples.parquet").equals(pq.read_table(b / "samples.parquet"))
    assert pq.read_table(a / "rejects.parquet").equals(pq.read_table(b / "rejects.parquet"))
    crops_a = sorted(p.relative_to(a) for p in (a / "crops").rglob("*.jpg"))
    assert crops_a == sorted(p.relative_to(b) for p in (b / "crops").rglob("*.jpg")) and crops_a
    assert all((a / p).read_bytes() == (b / p).read_bytes() for p in crops_a)


def test_tasks_wrap_the_library_with_docstrings_and_explicit_retries():
    for t, retries in ((filter_task, 1), (plan_task, 2), (perturb_shard_task, 2), (merge_task, 1)):
        assert t.retries == retries and inspect.getdoc(t.fn)


def test_default_runner_equals_the_stage_and_resumes(kept_parquet, reference, tmp_path):
    m = perturb_flow(str(kept_parquet), **outputs(tmp_path), params=PARAMS, task_runner="threads")
    assert m["n_samples"] == 72 and m["n_shards"] == 3 and m["shards_skipped"] == 0
    assert_same_output(tmp_path, reference)
    again = perturb_flow(str(kept_parquet), **outputs(tmp_path), params=PARAMS, task_runner="threads")
    assert again["shards_skipped"] == 3
    assert_same_output(tmp_path, reference)


def test_dask_local_cluster_with_two_workers_equals_the_default_runner(kept_parquet, reference, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        workers = set(cluster.scheduler.workers)
        assert len(workers) == 2
        m = perturb_flow(
            str(kept_parquet),
            **outputs(tmp_path),
            params=PARAMS,
            task_runner="dask",
            dask_address=cluster.scheduler_address,
        )
        ran_on = {s["worker"] for s in m["shards"]}
        assert ran_on and ran_on <= workers  # every shard ran on a worker of this cluster
        assert "perturb_shard_task" in cluster.scheduler.task_prefixes  # the shards went through its scheduler
        assert len(m["shards"]) == 3
    assert_same_output(tmp_path, reference)


def test_filter_task_equals_run_filter(tmp_path):
    from .conftest import build_tiny_omni3d

    d = build_tiny_omni3d(tmp_path / "omni3d")
    params = asdict(FilterConfig(inputs=[str(f) for f in d["files"]], image_root=str(d["root"])))
    got = filter_task(params, str(tmp_path / "a.parquet"), str(tmp_path / "r.parquet"), str(tmp_path / "m.json"))
    ref = run_filter(
        FilterConfig(**params), tmp_path / "a2.parquet", tmp_path / "r2.parquet", tmp_path / "m2.json", progress=False
    )
    assert got["total"] == ref.retention["total"] and got["total"]["after_geometric"] == 8
    assert pq.read_table(tmp_path / "a.parquet").equals(pq.read_table(tmp_path / "a2.parquet"))
    assert json.loads((tmp_path / "m.json").read_text())["datasets"] == ref.retention["datasets"]

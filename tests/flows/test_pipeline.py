"""flows.pipeline: stage order from dvc.yaml, the transient-only retry policy, and two reliability
checks on a real project (the repo's own stage commands on a tiny synthetic dataset):
a flow killed in the middle of `perturb` and rerun gives byte-identical outputs to the DVC stage
commands run without Prefect; a remote-model task whose server fails twice is retried and the
flow completes."""

from __future__ import annotations

import hashlib
import json
import shlex
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from flows.pipeline import (
    FAN_OUT_STAGES,
    REMOTE_STAGES,
    Stage,
    StageFailed,
    is_transient,
    order_stages,
    read_stages,
    run_pipeline,
    select,
)
from refineany3d.curation.judges import JudgeUnavailable
from refineany3d.errors import DataError

from ..curation.chat_server import ChatServer
from .flowkit import PY, REPO, flow_env

STAGES = ("filter", "semantic_filter", "perturb")
# Written only by one side: the run record has a timestamp, the shard folder is the flow's work dir.
NOT_COMPARED = ("data/semantic_run.json", "data/semantic_shards")


def test_stages_run_after_the_stages_whose_outputs_they_read():
    stages = read_stages(REPO / "dvc.yaml")
    names = [s.name for s in stages]
    assert set(names) == set(yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"])
    for i, s in enumerate(stages):
        for later in stages[i + 1 :]:
            assert not any(
                d == o or d.startswith(o.rstrip("/") + "/") for d in s.deps for o in later.outs
            ), f"{s.name} reads an output of {later.name}, which runs after it"
    assert names.index("semantic_filter") < names.index("perturb") < names.index("cot")


def test_a_dependency_cycle_and_an_unknown_stage_are_errors():
    a = Stage("a", "stages.a", (), deps=("x",), outs=("y",))
    b = Stage("b", "stages.b", (), deps=("y",), outs=("x",))
    with pytest.raises(ValueError, match="cycle"):
        order_stages([a, b])
    with pytest.raises(ValueError, match="unknown stage 'nope'"):
        select(read_stages(REPO / "dvc.yaml"), only=["nope"])
    assert [s.name for s in select(read_stages(REPO / "dvc.yaml"), start="filter", stop="perturb")] == list(STAGES)


def test_only_transient_errors_are_retried():
    assert is_transient(JudgeUnavailable("3 requests got no answer"))
    assert is_transient(StageFailed("semantic_filter", 3)) and not is_transient(StageFailed("export", 1))
    assert is_transient(ConnectionRefusedError()) and is_transient(TimeoutError())
    assert not is_transient(DataError("x.json", "images[0]", "bad K")) and not is_transient(ValueError("bad"))
    try:
        try:
            raise ConnectionResetError("peer went away")
        except ConnectionResetError as e:
            raise RuntimeError("judge failed") from e
    except RuntimeError as wrapped:
        assert is_transient(wrapped)
    assert set(FAN_OUT_STAGES) >= {"semantic_filter", "cot"} and {"semantic_filter", "cot"} <= set(REMOTE_STAGES)


# ---------------------------------------------------------------- a tiny project


def deep_update(base: dict, over: dict) -> dict:
    for k, v in over.items():
        base[k] = deep_update(dict(base.get(k) or {}), v) if isinstance(v, dict) else v
    return base


def make_project(root: Path, synth: Path, stages=STAGES, **over) -> Path:
    """dvc.yaml = the repo's stages (same commands); params = the repo's, pointed at the tiny data."""
    root.mkdir(parents=True, exist_ok=True)
    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    (root / "dvc.yaml").write_text(yaml.safe_dump({"stages": {k: dvc[k] for k in stages}}, sort_keys=False))
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    inputs = [str(synth / "Omni3D" / f"SynthStreet_{split}.json") for split in ("train", "val", "test")]
    deep_update(
        params,
        {
            "filter": {
                "inputs": inputs,
                "image_root": str(synth),
                "min_footprint_px": 6.0,
                "min_iou_tight_proj": 0.5,
                "max_truncation": 0.3,
                "min_visibility": 0.5,
            },
            "perturb": {"shard_size": 1},
            "flows": {"dask_workers": 1, "semantic_shards": 1, "remote_retry_delays_s": [0.0]},
        },
    )
    (root / "params.yaml").write_text(yaml.safe_dump(deep_update(params, over), sort_keys=False))
    return root


def run_dvc_commands(root: Path, stages=STAGES) -> None:
    """What `dvc repro` runs: each stage's cmd, in order, without Prefect."""
    dvc = yaml.safe_load((root / "dvc.yaml").read_text())["stages"]
    for name in stages:
        cmd = shlex.split(dvc[name]["cmd"])
        subprocess.run([PY, *cmd[1:]], cwd=root, check=True, env=flow_env("http://unused"), capture_output=True)


def digests(root: Path) -> dict[str, str]:
    """sha256 of every output file. A shard manifest is compared without its input `fingerprint`:
    perturb hashes the Arrow IPC bytes of the shard's slice, which differ when the stage's process
    pool pickled the slice (reported; the files the manifest lists are compared by content)."""
    out = {}
    for p in sorted((root / "data").rglob("*")) + sorted((root / "metrics").rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_file() and not rel.startswith(NOT_COMPARED):
            data = p.read_bytes()
            if p.name == "_manifest.json":
                data = json.dumps({k: v for k, v in json.loads(data).items() if k != "fingerprint"}).encode()
            out[rel] = hashlib.sha256(data).hexdigest()
    return out


def pipeline_cmd() -> list[str]:
    return [PY, "-m", "flows.pipeline", "--params", "params.yaml", "--dvc", "dvc.yaml"]


@pytest.fixture(scope="module")
def reference(synth_street, tmp_path_factory) -> Path:
    """The uninterrupted run: the three stage commands, as `dvc repro` runs them (no Prefect)."""
    ref = make_project(tmp_path_factory.mktemp("reference"), synth_street)
    run_dvc_commands(ref)
    return ref


def test_killed_in_the_middle_of_perturb_the_rerun_equals_an_uninterrupted_run(
    synth_street, reference, prefect_server, tmp_path
):
    ref = reference
    n_shards = len(list((ref / "data" / "crops").glob("*/_manifest.json")))
    assert n_shards >= 8
    flow = make_project(tmp_path / "flow", synth_street)
    proc = subprocess.Popen(
        pipeline_cmd(), cwd=flow, env=flow_env(prefect_server), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    t_end = time.time() + 180
    while not list((flow / "data" / "crops").glob("*/_manifest.json")) and proc.poll() is None and time.time() < t_end:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list((flow / "data" / "crops").glob("*/_manifest.json")))
    assert proc.returncode == -signal.SIGKILL and 1 <= done < n_shards, "the kill must land inside perturb"
    assert not (flow / "data" / "samples.parquet").exists()
    rerun = subprocess.run(pipeline_cmd(), cwd=flow, env=flow_env(prefect_server), capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "pipeline [threads]: 3 stages" in rerun.stdout
    a, b = digests(ref), digests(flow)
    assert a.keys() == b.keys() and any(k.endswith(".jpg") for k in a)
    assert [k for k in a if a[k] != b[k]] == []


def test_perturb_shards_fan_out_on_a_two_worker_dask_cluster(synth_street, reference, use_server, tmp_path):
    from distributed import LocalCluster

    from refineany3d.config import FlowsConfig

    root = make_project(tmp_path / "dask", synth_street, stages=("perturb",))
    (root / "data").mkdir()
    shutil.copy(reference / "data" / "judged.parquet", root / "data" / "judged.parquet")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        cfg = FlowsConfig(runner="dask", dask_address=cluster.scheduler_address)
        state = run_pipeline(str(root / "params.yaml"), str(root / "dvc.yaml"), cfg=cfg)
        assert state.is_completed(), state.message
        assert "perturb_shard_task" in cluster.scheduler.task_prefixes
        (summary,) = state.result()
        assert summary["workers"] == sorted(cluster.scheduler.workers)  # both workers ran shards
    a, b = digests(reference), digests(root)
    assert [k for k in b if not k.startswith("data/judged")] and all(a[k] == b[k] for k in b)
    assert {k for k in a if k.startswith("data/crops") or k == "data/samples.parquet"} <= b.keys()


class DownThenUp(ChatServer):
    """An OpenAI-compatible judge server that answers `status` (500) to its first `fail_first` requests."""

    def __init__(self, fail_first: int, status: str = "500") -> None:
        super().__init__()
        self.fail_first, self.status, self.n = fail_first, status, 0

    def next_action(self, category: str) -> str:
        with self.lock:
            self.n += 1
            return self.status if self.n <= self.fail_first else "ok"


def test_a_remote_task_that_fails_twice_is_retried_and_the_flow_completes(synth_street, use_server, tmp_path):
    import pyarrow.parquet as pq

    root = make_project(tmp_path / "p", synth_street, stages=("filter", "semantic_filter"))
    run_dvc_commands(root, stages=("filter",))
    rows = pq.read_metadata(root / "data" / "annotations.parquet").num_rows
    with DownThenUp(fail_first=2 * rows) as server:
        deep_update_file(
            root / "params.yaml",
            {
                "semantic_filter": {
                    "backend": "openai",
                    "base_url": server.base_url,
                    "max_retries": 0,
                    "timeout_s": 10.0,
                    "chunk_size": 1024,
                    "concurrency": 2,
                }
            },
        )
        state = run_pipeline(str(root / "params.yaml"), str(root / "dvc.yaml"), only=["semantic_filter"])
    assert state.is_completed(), state.message
    assert server.n >= 3 * rows  # attempts 1 and 2: every row got a 500; attempt 3: every row answered
    assert task_runs(state.state_details.flow_run_id, "judge_shard_task", 1) == [("Completed", 3)]  # ran 3 times
    judged = pq.read_table(root / "data" / "judged.parquet")
    rejects = pq.read_table(root / "data" / "rejects_semantic.parquet")
    assert judged.num_rows + rejects.num_rows == rows
    assert set(judged.column("judge_backend").to_pylist()) == {"openai-compat"}


def deep_update_file(path: Path, over: dict) -> None:
    path.write_text(yaml.safe_dump(deep_update(yaml.safe_load(path.read_text()), over), sort_keys=False))


def task_runs(flow_run_id, prefix: str, n: int, timeout: float = 30.0) -> list[tuple[str, int]]:
    """(state name, run_count) of the task runs named prefix* of a flow run, in start order; waits
    until n of them are final (the server ingests task runs asynchronously)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId
    from prefect.client.schemas.sorting import TaskRunSort

    t_end = time.time() + timeout
    with get_client(sync_client=True) as client:
        while True:
            runs = client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id])),
                sort=TaskRunSort.EXPECTED_START_TIME_ASC,
            )
            got = [(r.state.name, r.run_count) for r in runs if r.name.startswith(prefix) and r.state.is_final()]
            if len(got) >= n or time.time() > t_end:
                return got
            time.sleep(0.5)


def test_a_config_error_is_not_retried_and_a_flow_retry_takes_finished_stages_from_the_run_cache(
    synth_street, use_server, tmp_path
):
    import pyarrow.parquet as pq

    root = make_project(tmp_path / "p", synth_street, stages=("filter", "semantic_filter"))
    run_dvc_commands(root, stages=("filter",))
    rows = pq.read_metadata(root / "data" / "annotations.parquet").num_rows
    with DownThenUp(fail_first=1, status="400") as server:  # 400: the server refuses (e.g. a wrong model name)
        deep_update_file(
            root / "params.yaml",
            {
                "semantic_filter": {
                    "backend": "openai",
                    "base_url": server.base_url,
                    "max_retries": 0,
                    "chunk_size": 1024,
                    "concurrency": 1,
                },
                "flows": {"flow_retries": 1},
            },
        )
        state = run_pipeline(str(root / "params.yaml"), str(root / "dvc.yaml"))
    assert state.is_completed(), state.message
    assert server.n > rows  # the flow retry judged every row
    runs = state.state_details.flow_run_id
    assert task_runs(runs, "judge_shard_task", 2) == [("Failed", 1), ("Completed", 1)]  # no task retry on a 400
    assert task_runs(runs, "stage-", 2) == [("Completed", 1), ("Cached", 1)]  # filter: run once, then the run cache

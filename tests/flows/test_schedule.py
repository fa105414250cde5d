"""The auto-labeling deployment on a real Prefect server: `python -m flows.autolabel --serve` with a
schedule registers the deployment, the server's scheduler creates runs, the serving process runs
one, and the images land in the outbox. (An interval of a few seconds stands in for the cron so
the test does not wait for a minute boundary; the cron path is the same `serve(schedule=...)`.)"""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from .flowkit import N_IMAGES, PY, REPO, flow_env

pytestmark = pytest.mark.slow


def completed_runs(deployment: str) -> list:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        DeploymentFilter,
        DeploymentFilterName,
        FlowRunFilter,
        FlowRunFilterState,
        FlowRunFilterStateType,
    )

    with get_client(sync_client=True) as client:
        return client.read_flow_runs(
            deployment_filter=DeploymentFilter(name=DeploymentFilterName(any_=[deployment])),
            flow_run_filter=FlowRunFilter(state=FlowRunFilterState(type=FlowRunFilterStateType(any_=["COMPLETED"]))),
        )


def test_the_served_deployment_runs_on_its_schedule(job, use_server):
    serve = subprocess.Popen(
        [PY, "-m", "flows.autolabel", "--serve", "--interval", "5", "--params", str(job["params"])],
        cwd=REPO,
        env=flow_env(use_server, PREFECT_RUNNER_POLL_FREQUENCY="2"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        t_end, runs = time.time() + 240, []
        while not runs and time.time() < t_end and serve.poll() is None:
            time.sleep(2)
            runs = completed_runs("autolabel-inbox")
        assert runs, f"no scheduled run completed; serve exited {serve.poll()}"
        assert runs[0].auto_scheduled  # created by the server's scheduler, not by hand
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            out, _ = serve.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            serve.kill()
            out, _ = serve.communicate()
    assert len(list(job["outbox"].glob("*.json"))) == N_IMAGES, out[-3000:]

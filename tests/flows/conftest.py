"""Fixtures of the orchestration tests: ONE real `prefect server start` for the whole folder (a
throw-away PREFECT_HOME, analytics off, a 2 s scheduler loop), so each flow process costs ~1 s
instead of a temporary server's ~7 s; a tiny synthetic dataset (with depth maps) and an
auto-labeling inbox built from it.
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
import yaml

if "PREFECT_HOME" not in os.environ:  # before any flow module imports prefect
    os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="refineany3d-prefect-home-")
    atexit.register(shutil.rmtree, os.environ["PREFECT_HOME"], ignore_errors=True)
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
os.environ.setdefault("PREFECT_LOGGING_TO_API_ENABLED", "false")  # no log shipping to a server torn down first
os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", tempfile.mkdtemp(prefix="refineany3d-dask-"))

from .flowkit import N_IMAGES, PY, REPO, free_port, wait_healthy  # noqa: E402


@pytest.fixture(scope="session")
def prefect_server(tmp_path_factory) -> str:
    """A real Prefect server on 127.0.0.1 (own PREFECT_HOME); yields its API URL."""
    home = tmp_path_factory.mktemp("prefect-server-home")
    port = free_port()
    env = dict(
        os.environ,
        PREFECT_HOME=str(home),
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PREFECT_SERVER_SERVICES_SCHEDULER_LOOP_SECONDS="2",
        PREFECT_UI_ENABLED="false",
        PREFECT_SERVER_LOGGING_LEVEL="WARNING",
    )
    env.pop("PREFECT_API_URL", None)
    log = open(home / "server.log", "w")
    proc = subprocess.Popen(
        [str(Path(PY).parent / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port), "--no-ui"],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}/api"
    try:
        wait_healthy(url, proc)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@pytest.fixture
def use_server(prefect_server):
    """Point this process's flows at the session server."""
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings(updates={PREFECT_API_URL: prefect_server}):
        yield prefect_server


@pytest.fixture(scope="session")
def synth_street(tmp_path_factory) -> Path:
    """A tiny synthetic street dataset (160 x 120, 16 scenes, depth maps): ROOT/Omni3D/SynthStreet_*.json."""
    from refineany3d.synth import generate, resolve_preset

    root = tmp_path_factory.mktemp("synth_street")
    generate(
        root, resolve_preset("tiny", 16, novel_camera_images=0), seed=0, workers=2, regimes=("street",), progress=False
    )
    return root


@pytest.fixture
def job(synth_street, tmp_path) -> dict:
    """An inbox with N_IMAGES synthetic test images, and a params file whose job points at it."""
    from refineany3d.jobs.inbox import drop_into_inbox

    inbox = tmp_path / "inbox"
    names = drop_into_inbox(synth_street / "Omni3D" / "SynthStreet_test.json", synth_street, inbox, limit=N_IMAGES)
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["autolabel_job"].update(
        inbox=str(inbox),
        outbox=str(tmp_path / "outbox"),
        ledger=str(tmp_path / "ledger.sqlite"),
        work_dir=str(tmp_path / "work"),
        backend="geometric",
        priors_from=[str(synth_street / "Omni3D" / "SynthStreet_train.json")],
    )
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    return {
        "params": tmp_path / "params.yaml",
        "names": names,
        **{k: Path(v) for k, v in params["autolabel_job"].items() if k in ("inbox", "outbox", "ledger")},
    }

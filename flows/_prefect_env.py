"""Quiet, self-contained Prefect (and Dask) defaults for every flow of the project.

Imported by `flows/__init__.py`, i.e. before any flow module imports prefect, so each
`python -m flows.<name>` and every test that imports a flow gets, unless the variable is already
set in the environment (an explicit setting always wins):

    PREFECT_HOME=<repo>/runs/prefect             prefect.db, result storage, profiles (gitignored;
                                                 ~/.prefect may be read-only in CI)
    PREFECT_SERVER_ANALYTICS_ENABLED=false       no telemetry (the machine has no network)
    PREFECT_LOGGING_LEVEL=WARNING                prefect.* loggers: warnings and errors only
                                                 (INFO shows "Starting temporary server", task states)
    PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS=90   a fresh database migrates first (12 s measured)
    PREFECT_TASKS_RUNNER_THREAD_POOL_MAX_WORKERS=8        default: one thread per submitted task
    DASK_TEMPORARY_DIRECTORY=<repo>/runs/dask    worker scratch (default /tmp/dask-scratch-space)
    DASK_LOGGING__DISTRIBUTED=warning            nanny / worker / scheduler INFO lines off

The logger "EventsWorker" ("Still processing items: N remaining") is not under "prefect", so
PREFECT_LOGGING_LEVEL does not reach it; `configure()` sets it to ERROR directly. For more detail
run with PREFECT_LOGGING_LEVEL=INFO (or DEBUG). With PREFECT_API_URL unset each process starts
a temporary server (~6-8 s); export PREFECT_API_URL=http://127.0.0.1:4200/api to use a running
`prefect server start` instead (docs/orchestration.md).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RUN_DIR = REPO / "runs"


def defaults(run_dir: Path = RUN_DIR) -> dict[str, str]:
    """The environment defaults above, with paths under run_dir."""
    return {
        "PREFECT_HOME": str(run_dir / "prefect"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_LOGGING_LEVEL": "WARNING",
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90",
        "PREFECT_TASKS_RUNNER_THREAD_POOL_MAX_WORKERS": "8",
        "DASK_TEMPORARY_DIRECTORY": str(run_dir / "dask"),
        "DASK_LOGGING__DISTRIBUTED": "warning",
    }


def configure(run_dir: Path = RUN_DIR) -> dict[str, str]:
    """Set every default that is not already in os.environ; returns the values in effect."""
    for key, value in defaults(run_dir).items():
        os.environ.setdefault(key, value)
    Path(os.environ["PREFECT_HOME"]).mkdir(parents=True, exist_ok=True)
    logging.getLogger("EventsWorker").setLevel(logging.ERROR)
    return {key: os.environ[key] for key in defaults(run_dir)}

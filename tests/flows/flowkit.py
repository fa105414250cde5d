"""Helpers of the orchestration tests (a module of its own: `conftest` names collide across folders)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
N_IMAGES = 3  # images in the auto-labeling job's inbox fixture


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_healthy(url: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t_end = time.time() + timeout
    while time.time() < t_end:
        if proc.poll() is not None:
            raise RuntimeError(f"prefect server exited with {proc.returncode}")
        try:
            if httpx.get(f"{url}/health", timeout=2.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise TimeoutError(f"prefect server at {url} not healthy after {timeout:.0f} s")


def flow_env(api_url: str, **extra: str) -> dict[str, str]:
    """Environment of a flow subprocess: the session server, the repo importable."""
    env = dict(os.environ, PREFECT_API_URL=api_url, PYTHONPATH=os.pathsep.join([str(REPO / "src"), str(REPO)]))
    env.update(extra)
    return env

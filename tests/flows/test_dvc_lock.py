"""Two `dvc repro` at once in one checkout: the second fails at once with DVC's lock message and a
non-zero status, the first finishes, and the outputs and dvc.lock are intact (not corrupted)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

DVC = Path(sys.executable).parent / "dvc"
SLOW = """\
import pathlib, sys, time
pathlib.Path("started").write_text("1")
time.sleep(float(sys.argv[1]))
pathlib.Path("out.txt").write_text("slow stage output\\n")
"""
DVC_YAML = """\
stages:
  slow:
    cmd: python slow.py 8
    deps: [slow.py]
    outs: [out.txt]
"""


def dvc_env(repo: Path) -> dict[str, str]:
    return dict(
        os.environ,
        DVC_NO_ANALYTICS="1",
        DVC_SITE_CACHE_DIR=str(repo.parent / "site"),
        PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
    )


def dvc(repo: Path, *args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(DVC), *args], cwd=repo, env=dvc_env(repo), capture_output=True, text=True, **kw)


@pytest.mark.skipif(not DVC.exists(), reason="dvc is not installed in this environment")
def test_a_second_repro_fails_clearly_and_the_first_completes(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    assert dvc(repo, "init", "-q").returncode == 0
    (repo / "slow.py").write_text(SLOW)
    (repo / "dvc.yaml").write_text(DVC_YAML)
    first = subprocess.Popen(
        [str(DVC), "repro"], cwd=repo, env=dvc_env(repo), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    t_end = time.time() + 60
    while not (repo / "started").exists() and first.poll() is None and time.time() < t_end:
        time.sleep(0.05)
    assert (repo / "started").exists(), "the first repro never started its stage"
    second = dvc(repo, "repro", timeout=60)
    assert first.poll() is None, "the second repro must have run while the first was still running"
    assert second.returncode == 255
    message = (
        second.stderr + second.stdout
    )  # DVC 3.67: "'<repo>/out.txt' is busy, it is being blocked by: (PID n): dvc repro"
    assert "is busy, it is being blocked by" in message or "Unable to acquire lock" in message, message
    out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert (repo / "out.txt").read_text() == "slow stage output\n"
    assert "out.txt" in (repo / "dvc.lock").read_text()
    assert "up to date" in dvc(repo, "status").stdout

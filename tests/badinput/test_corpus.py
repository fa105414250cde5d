"""Runs the bad-input corpus (corpus.py) through the real command line, one subprocess per case,
so the exit status and stderr are what a user sees. Every case, besides its own expectation:
no traceback, no input file changed, and no output written when it fails."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from .corpus import CASES, Case, fresh_copy, make_workspace

CLI = [sys.executable, "-m", "refineany3d.cli"]


@pytest.fixture(scope="session")
def good_workspace(tmp_path_factory) -> Path:
    return make_workspace(tmp_path_factory.mktemp("badinput") / "good")


def snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def run_cli(argv: list[str], timeout: float) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    env.pop("REFINEANY3D_DEBUG", None)
    return subprocess.run(CLI + argv, capture_output=True, text=True, timeout=timeout, env=env)


@dataclass
class Ran:
    w: Path
    before: dict[str, str]
    after: dict[str, str]
    r: subprocess.CompletedProcess


def run_case(c: Case, good: Path, where: Path) -> Ran:
    w = fresh_copy(good, where)
    argv = c.setup(w)
    before = snapshot(w)
    r = run_cli(argv, c.timeout)
    return Ran(w, before, snapshot(w), r)


@pytest.fixture(scope="session")
def ran(request, good_workspace, tmp_path_factory) -> dict[str, Ran]:
    """The selected cases, run a few at a time (each is one short CLI process, mostly start-up)."""
    selected = [
        item.callspec.params["c"]
        for item in request.session.items
        if getattr(item, "callspec", None) and isinstance(item.callspec.params.get("c"), Case)
    ]
    root = tmp_path_factory.mktemp("cases")
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {c.id: pool.submit(run_case, c, good_workspace, root / f"case{i}") for i, c in enumerate(selected)}
        return {k: f.result() for k, f in futures.items()}


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_case(c: Case, ran):
    _w, before, r = ran[c.id].w, ran[c.id].before, ran[c.id].r
    text = r.stdout if c.rc == 0 else r.stderr
    assert r.returncode == c.rc, f"exit {r.returncode}, expected {c.rc}\nstdout: {r.stdout}\nstderr: {r.stderr}"
    assert "Traceback" not in r.stderr, r.stderr
    for word in c.says:
        assert word in text, f"{word!r} not in the message: {text}"
    for word in c.never_says:
        assert word not in r.stderr + r.stdout, f"{word!r} shown: {r.stderr}"
    after = ran[c.id].after
    changed = [k for k, v in before.items() if after.get(k) != v and k not in c.changes_allowed]
    assert not changed, f"inputs changed or removed: {changed}"
    if c.rc != 0:
        created = [k for k in after if k not in before]
        assert not created, f"a failed run wrote {created}"
        last = r.stderr.strip().splitlines()[-1]  # the message is the last line (argparse's usage is above it)
        assert last.startswith("refineany3d ") and ": error: " in last, r.stderr


def test_every_entry_point_has_cases():
    per_entry = Counter(c.entry for c in CASES)
    for entry in (
        "convert kitti",
        "convert kitti-results",
        "convert to-kitti",
        "viz",
        "refine",
        "bench refine3d",
        "eval omni3d",
        "eval kitti",
        "synth",
    ):
        assert per_entry[entry] >= 3 if entry != "eval kitti" else per_entry[entry] >= 2, (entry, per_entry)
    assert len({c.id for c in CASES}) == len(CASES)


def test_ctrl_c_exits_130_without_a_traceback_or_temp_files(tmp_path):
    """SIGINT while synth renders: exit 130, one line, and no orphan .tmp under its output."""
    out = tmp_path / "synth"
    p = subprocess.Popen(
        CLI + ["synth", "--out", str(out), "--preset", "tiny", "--images", "40", "--workers", "1", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a background job (nohup, CI runners) inherits SIGINT ignored: restore it for the child
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60
        while not out.is_dir() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
        time.sleep(0.5)
        assert p.poll() is None, "synth ended before it could be interrupted"
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr, stderr
    assert not [q for q in out.rglob("*.tmp")], list(out.rglob("*.tmp"))

"""Plug-ins join the registries as installed distributions do, through entry points (a real
.dist-info folder on sys.path, no mock): a decision backend (group refineany3d.backends) and a CLI
subcommand (group refineany3d.commands)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from refineany3d.plugins import installed, resolve

PLUGIN = """
from refineany3d.refine.backends.trivial import AlwaysOkDecider


def make(spec, threads=2, seed=0):
    d = AlwaysOkDecider()
    d.name = "plugin-ok(" + spec.partition(":")[2] + ")"
    return d


def add_hello(sub):
    p = sub.add_parser("hello", help="a plug-in's command")
    p.set_defaults(func=lambda args: "hello from a plug-in")
"""


@pytest.fixture
def plugin_dist(tmp_path: Path) -> Path:
    (tmp_path / "ra3d_plugin.py").write_text(PLUGIN)
    info = tmp_path / "ra3d_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ra3d-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[refineany3d.backends]\nplugin-ok = ra3d_plugin:make\n\n"
        "[refineany3d.commands]\nhello = ra3d_plugin:add_hello\n"
    )
    return tmp_path


def test_an_installed_backend_is_found_by_name(plugin_dist, monkeypatch):
    from refineany3d.refine.backends import registry

    monkeypatch.syspath_prepend(str(plugin_dist))
    monkeypatch.setattr(registry, "BACKENDS", dict(registry.BACKENDS))  # leave the real table as it was
    monkeypatch.setattr(registry, "_JOINED", [])  # scan the installed plug-ins again, with this one on the path
    assert installed("refineany3d.backends") == {"plugin-ok": "ra3d_plugin:make"}
    d = registry.make_decider("plugin-ok:anything")
    assert d.name == "plugin-ok(anything)"
    with pytest.raises(registry.BackendError, match="unknown decision backend"):
        registry.make_decider("no-such-plugin")


def test_an_installed_command_joins_the_cli(plugin_dist):
    env = {"PYTHONPATH": str(plugin_dist), "PATH": "/usr/bin:/bin"}
    run = [sys.executable, "-m", "refineany3d.cli"]
    r = subprocess.run([*run, "hello"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "hello from a plug-in", r.stderr
    r = subprocess.run([*run, "--help"], env=env, capture_output=True, text=True, timeout=120)
    assert "hello" in r.stdout and "refine" in r.stdout


def test_a_target_must_name_module_and_function():
    assert resolve("os.path:join") is __import__("os").path.join
    with pytest.raises(ValueError, match="package.module:function"):
        resolve("os.path.join")

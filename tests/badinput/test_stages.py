"""The bad-input corpus for the DVC stages' readers (`python -m stages.<name>`): a malformed,
unknown-key or missing params file, and a bad input file, end in ONE line naming the stage and
the file, exit 2, no traceback (the handler in stages/__init__.py)."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
STAGES = ["filter", "perturb", "detect", "calibrate_fusion", "retrain", "evaluate"]
PARAMS = {
    "malformed params": ("filter: [unclosed\n", ("p.yaml", "not valid YAML", "line 2")),
    "unknown key": ("filter:\n  no_such_threshold: 3\n", ("unknown keys", "no_such_threshold")),
    "missing params": (None, ("p.yaml", "No such file")),
}


def dvc_argv(name: str) -> list[str]:
    """The arguments dvc.yaml gives `stages.<name>` (its first stage that runs it), --params left
    out: a stage script has no default paths, dvc.yaml is their one source."""
    for st in yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"].values():
        argv = shlex.split(st["cmd"])
        if argv[:3] == ["python", "-m", f"stages.{name}"]:
            rest, out = argv[3:], []
            while rest:
                flag = rest.pop(0)
                if flag == "--params":
                    rest.pop(0)
                else:
                    out.append(flag)
            return out
    raise KeyError(name)


def run_stage(name: str, *argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    return subprocess.run(
        [sys.executable, "-m", f"stages.{name}", *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("case", sorted(PARAMS))
def test_a_bad_params_file_is_one_line_and_exit_2(tmp_path, stage, case):
    text, words = PARAMS[case]
    if text is not None:
        (tmp_path / "p.yaml").write_text(text)
    r = run_stage(stage, "--params", str(tmp_path / "p.yaml"), *dvc_argv(stage), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith(f"stages.{stage}: error: ")
    for w in words:
        assert w in r.stderr, r.stderr


def test_a_binary_dataset_file_in_the_filter_is_named(tmp_path):
    (tmp_path / "ds.json").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "p.yaml").write_text(f"filter:\n  inputs: [{tmp_path / 'ds.json'}]\n  image_root: {tmp_path}\n")
    r = run_stage(
        "filter",
        "--params",
        str(tmp_path / "p.yaml"),
        "--out",
        str(tmp_path / "a.parquet"),
        "--rejects",
        str(tmp_path / "r.parquet"),
        "--metrics",
        str(tmp_path / "m.json"),
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "ds.json" in r.stderr
    assert not (tmp_path / "a.parquet").exists()  # nothing half-written


def test_a_bug_keeps_its_traceback(tmp_path):
    """Only errors on user input are shortened: anything else is a bug and shows where it is."""
    code = "import stages, sys; sys.argv = ['stages.x']; raise RuntimeError('a bug')"
    r = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and "Traceback" in r.stderr and "a bug" in r.stderr


def test_stage_paths_come_only_from_dvc_yaml():
    """No stage script defaults a path (--params aside), and each dvc.yaml cmd passes every path
    its script requires, so dvc.yaml stays the one place where stage paths are written."""
    import re

    required = re.compile(r'add_argument\(\s*"(--[a-z0-9-]+)",\s*type=Path,\s*required=True')
    scripts = {p.stem: p.read_text() for p in (REPO / "stages").glob("*.py") if p.stem != "__init__"}
    defaulted = {n: re.findall(r'"(--[a-z0-9-]+)",\s*type=Path,\s*default=Path\(', s) for n, s in scripts.items()}
    assert {n: d for n, d in defaulted.items() if set(d) - {"--params"}} == {}
    for name, st in yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"].items():
        argv = shlex.split(st["cmd"])
        script = scripts[argv[2].split(".")[1]]
        missing = set(required.findall(script)) - set(argv)
        assert not missing, f"dvc.yaml stage {name} does not pass {sorted(missing)}"

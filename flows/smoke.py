"""The smoke profile: the whole DVC pipeline, every stage (the tiny VLM included), on tiny sizes,
in a scratch copy of the checkout, then a check that every metrics file exists and parses.

    python -m flows.smoke [--dir runs/smoke] [--profile params_smoke.yaml] [--fresh] [--targets STAGE ...]
    make smoke                                    (the same; .ci/run calls it after `make test`)

How: the checkout's source files (`git ls-files -co --exclude-standard`: tracked and new,
not ignored) are synced into DIR/repo, which becomes its own git + DVC repository; its
params.yaml = the checkout's params.yaml with the overlay `params_smoke.yaml` applied (only
the keys it names change; every section is validated by refineany3d.config, so an overlay key
that the code does not know is an error); `../shared` is linked beside it so the real-data
deps resolve; then `dvc repro` runs there. The scratch keeps its data, DVC cache and dvc.lock
between runs, so a second `make smoke` is a no-op unless code or params changed (`--fresh`
starts over). The checkout's own data/, models/, dvc.lock are never touched. Library code runs
from DIR/repo/src (PYTHONPATH), not from the editable install.

The overlay is a partial params file: a mapping section -> key -> value. A key whose value is a
config section (a nested dataclass, e.g. vlm.stage1) is merged key by key; any other value (a
list, or a mapping such as kitti.roots) replaces the base value whole. Two keys are not params:
`extends: OTHER.yaml` (that profile's overlays apply first) and `unused: {stage: [path, ...]}`,
the deps and outs of dvc.yaml stages that the profile's own params never make them read or
write (e.g. comparison models the demo does not show); the scratch's dvc.yaml drops them, so
`dvc repro TARGETS` does not build what the targets will not read. A listed path that the stage
does not name is an error, and a stage that does read a dropped dep fails on the missing file.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import fields, is_dataclass
from pathlib import Path

import yaml

from refineany3d.config import Params
from refineany3d.io.atomic import atomic_write_json

REPO = Path(__file__).resolve().parents[1]
PROFILE = REPO / "params_smoke.yaml"
DEFAULT_DIR = REPO / "runs" / "smoke"
# Never copied into the scratch: it keeps its own lock file (the checkout's belongs to other params).
NOT_SYNCED = {"dvc.lock", "params.yaml", "dvc.yaml"}
NOT_PARAMS = ("extends", "unused")
FALLBACK_SKIP = {
    ".git",
    ".venv",
    "runs",
    "data",
    "models",
    "metrics",
    "plots",
    "reports",
    "__pycache__",
    ".pytest_cache",
}


# ---------------------------------------------------------------- params overlay


def section_type(cls: type, name: str) -> type | None:
    """The dataclass type of field `name` of dataclass cls, or None when it is a plain value."""
    for f in fields(cls):
        if f.name == name:
            t = f.type
            if isinstance(t, str):
                import refineany3d.config as config

                t = getattr(config, t, None)
            return t if is_dataclass(t) else None
    raise KeyError(name)


def apply_overlay(base: dict, overlay: dict, cls: type = Params, where: str = "params") -> dict:
    """base with overlay's values; nested config sections merge key by key, other values replace."""
    if not isinstance(overlay, dict):
        raise ValueError(f"{where}: the overlay must be a mapping, got {type(overlay).__name__}")
    out = dict(base)
    for key, value in overlay.items():
        try:
            sub = section_type(cls, key)
        except KeyError:
            raise ValueError(f"{where}.{key}: not a key of refineany3d.config ({cls.__name__})") from None
        if sub is not None and isinstance(value, dict):
            out[key] = apply_overlay(dict(base.get(key) or {}), value, sub, f"{where}.{key}")
        else:
            out[key] = value
    return out


def profile_chain(profile: Path) -> list[dict]:
    """The raw overlays of a profile in the order they apply: a profile may start from another one
    (`extends: params_smoke.yaml`, a path relative to it), whose overlays apply first."""
    overlay = yaml.safe_load(profile.read_text()) or {}
    parent = overlay.get("extends")
    return ([] if parent is None else profile_chain(profile.parent / parent)) + [overlay]


def profile_overlays(profile: Path) -> list[dict]:
    """The params overlays of a profile in the order they apply (without its NOT_PARAMS keys)."""
    return [{k: v for k, v in o.items() if k not in NOT_PARAMS} for o in profile_chain(profile)]


def profile_unused(profile: Path) -> dict[str, list[str]]:
    """The profile's `unused` deps / outs per stage, its parents' first (lists of one stage add up)."""
    out: dict[str, list[str]] = {}
    for overlay in profile_chain(profile):
        for stage, paths in (overlay.get("unused") or {}).items():
            if not isinstance(paths, list):
                raise ValueError(f"{profile}: unused.{stage} must be a list of paths")
            out[stage] = out.get(stage, []) + [str(x) for x in paths]
    return out


def out_path(entry) -> str:
    """The path of a dvc.yaml outs / metrics entry (a plain path, or {path: options})."""
    return next(iter(entry)) if isinstance(entry, dict) else entry


def pruned_stages(stages: dict, unused: dict[str, list[str]], where: str) -> dict:
    """dvc.yaml's stages without the `unused` deps and outs (metrics and plots stay)."""
    out = dict(stages)
    for name, paths in unused.items():
        if name not in stages:
            raise ValueError(f"{where}: unused.{name}: no such stage in dvc.yaml")
        stage = dict(stages[name])
        outs = [out_path(o) for o in stage.get("outs", [])]
        missing = [x for x in paths if x not in stage.get("deps", []) and x not in outs]
        if missing:
            raise ValueError(f"{where}: unused.{name}: {missing} are neither deps nor outs of that stage")
        stage["deps"] = [d for d in stage.get("deps", []) if d not in paths]
        if "outs" in stage:
            stage["outs"] = [o for o in stage["outs"] if out_path(o) not in paths]
        out[name] = stage
    return out


def scratch_dvc_yaml(repo: Path, profile: Path) -> str:
    """The scratch's dvc.yaml: the checkout's, verbatim unless the profile names `unused` paths."""
    text = (repo / "dvc.yaml").read_text()
    unused = profile_unused(profile)
    if not unused:
        return text
    doc = yaml.safe_load(text)
    doc["stages"] = pruned_stages(doc["stages"], unused, str(profile))
    header = f"# GENERATED by flows/smoke.py: dvc.yaml without the unused deps / outs of {profile.name}.\n"
    return header + yaml.safe_dump(doc, sort_keys=False, width=1000)


def profile_params(base: Path = REPO / "params.yaml", profile: Path = PROFILE) -> dict:
    """params.yaml with the profile applied, validated by the config dataclasses."""
    merged = yaml.safe_load(base.read_text()) or {}
    for overlay in profile_overlays(profile):
        merged = apply_overlay(merged, overlay)
    Params.from_dict(merged)
    return merged


# ---------------------------------------------------------------- the scratch copy


def source_files(repo: Path) -> list[str]:
    """Files of the checkout (tracked + untracked, not ignored); a walk when it is not a git checkout."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=repo, check=True, capture_output=True
        ).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        names = [
            str(p.relative_to(repo))
            for p in repo.rglob("*")
            if p.is_file() and not FALLBACK_SKIP & set(p.relative_to(repo).parts)
        ]
    return sorted(n for n in names if n not in NOT_SYNCED and (repo / n).is_file())


def sync_tree(repo: Path, dest: Path) -> int:
    """Copy changed source files into dest, delete those that left the checkout; returns copies made."""
    manifest = dest / ".smoke_files.json"
    old = set(json.loads(manifest.read_text())) if manifest.is_file() else set()
    names = source_files(repo)
    copied = 0
    for name in names:
        src, dst = repo / name, dest / name
        st = src.stat()
        if dst.is_file() and dst.stat().st_size == st.st_size and int(dst.stat().st_mtime) == int(st.st_mtime):
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
        copied += 1
    for gone in old - set(names):
        (dest / gone).unlink(missing_ok=True)
    manifest.write_text(json.dumps(names))
    return copied


def link_outside_deps(repo: Path, dest: Path) -> list[str]:
    """Link each top-level folder that dvc.yaml reaches through ../ (../shared) beside dest."""
    stages = yaml.safe_load((repo / "dvc.yaml").read_text())["stages"]
    tops = {Path(d).parts[1] for s in stages.values() for d in s.get("deps", []) if str(d).startswith("../")}
    made = []
    for top in sorted(tops):
        link, target = dest.parent / top, (repo.parent / top).resolve()
        if target.exists() and not link.exists():
            link.symlink_to(target, target_is_directory=True)
            made.append(top)
    return made


def prepare(scratch: Path, profile: Path, fresh: bool = False) -> Path:
    """The scratch repository DIR/repo, synced, with the profile's params.yaml; returns its path."""
    if fresh and scratch.exists():
        shutil.rmtree(scratch)
    dest = scratch / "repo"
    dest.mkdir(parents=True, exist_ok=True)
    sync_tree(REPO, dest)
    link_outside_deps(REPO, dest)
    if not (dest / ".git").exists():
        subprocess.run(["git", "init", "-q"], cwd=dest, check=True)
    merged = profile_params(REPO / "params.yaml", profile)
    header = f"# GENERATED by flows/smoke.py: params.yaml + {profile.name}. Do not edit.\n"
    write_if_changed(dest / "params.yaml", header + yaml.safe_dump(merged, sort_keys=False))
    write_if_changed(dest / "dvc.yaml", scratch_dvc_yaml(REPO, profile))
    return dest


def write_if_changed(path: Path, text: str) -> None:
    """Write text unless the file already holds it (its mtime then stays)."""
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)


def scratch_env(dest: Path) -> dict[str, str]:
    """Environment of the scratch's DVC run: its own src first, the venv's python, quiet DVC."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(dest / "src"), str(dest)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
    )
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env.setdefault("DVC_NO_ANALYTICS", "1")
    env.setdefault("DVC_SITE_CACHE_DIR", str(dest.parent / "dvc_site_cache"))
    env.setdefault("HF_HUB_OFFLINE", "1")
    return env


def dvc_command(*args: str) -> list[str]:
    """`dvc ARGS` with the venv's dvc (else the one on PATH)."""
    exe = Path(sys.executable).parent / "dvc"
    return [str(exe) if exe.exists() else "dvc", *args]


STAGE_START = re.compile(rb"Running stage '([A-Za-z0-9_@.-]+)'")


def timed_repro(dest: Path, targets: list[str]) -> tuple[int, dict[str, float]]:
    """`dvc repro TARGETS` in the scratch, timed per stage (timed_run)."""
    return timed_run(dvc_command("repro", *targets), dest, scratch_env(dest))


def timed_run(cmd: list[str], cwd: Path, env: dict | None = None) -> tuple[int, dict[str, float]]:
    """Run `cmd` with its output passed through as it comes (progress bars included); returns (exit
    code, seconds per stage that ran), timed from one "Running stage 'X'" line to the next."""
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    times: dict[str, float] = {}
    current, since, tail = None, time.perf_counter(), b""
    while chunk := os.read(proc.stdout.fileno(), 65536):
        sys.stdout.buffer.write(chunk)
        sys.stdout.buffer.flush()
        tail, last = tail + chunk, 0
        for m in STAGE_START.finditer(tail):
            now = time.perf_counter()
            if current is not None:
                times[current] = round(now - since, 1)
            current, since, last = m.group(1).decode(), now, m.end()
        tail = tail[last:]
        tail = tail[tail.rfind(b"\n") + 1 :][-4096:]  # a partial line waits for its end
    rc = proc.wait()
    if current is not None:
        times[current] = round(time.perf_counter() - since, 1)
    return rc, times


def times_line(times: dict[str, float], top: int = 8) -> str:
    """The slowest stages, e.g. 'train_decision 131 s, evaluate_closed_set 96 s, ...'."""
    slow = sorted(times.items(), key=lambda kv: -kv[1])[:top]
    rest = sum(times.values()) - sum(t for _, t in slow)
    return ", ".join(f"{k} {t:.0f} s" for k, t in slow) + (f", {len(times) - top} more {rest:.0f} s" if rest else "")


# ---------------------------------------------------------------- checks


def metrics_files(dest: Path) -> list[str]:
    """Every `metrics:` path of dvc.yaml."""
    stages = yaml.safe_load((dest / "dvc.yaml").read_text())["stages"]
    out = []
    for stage in stages.values():
        for entry in stage.get("metrics", []):
            out += list(entry) if isinstance(entry, dict) else [entry]
    return out


def check_metrics(dest: Path) -> list[str]:
    """Problems: a metrics file that is missing or does not parse (JSON / YAML)."""
    problems = []
    for rel in metrics_files(dest):
        path = dest / rel
        if not path.is_file():
            problems.append(f"{rel}: missing")
            continue
        try:
            value = json.loads(path.read_text()) if path.suffix == ".json" else yaml.safe_load(path.read_text())
        except ValueError as e:
            problems.append(f"{rel}: does not parse: {e}")
            continue
        if not isinstance(value, dict | list) or not value:
            problems.append(f"{rel}: empty or not a mapping/list")
    return problems


def run_smoke(
    scratch: Path = DEFAULT_DIR, profile: Path = PROFILE, fresh: bool = False, targets: list[str] | None = None
) -> dict:
    """Prepare the scratch, `dvc repro` there, check the metrics; returns a summary (raises on failure)."""
    t0 = time.perf_counter()
    dest = prepare(scratch, profile, fresh)
    t1 = time.perf_counter()
    rc, times = timed_repro(dest, targets or [])
    t2 = time.perf_counter()
    atomic_write_json(dest / "stage_times.json", times, indent=1)
    if rc != 0:
        raise SystemExit(f"smoke: `dvc repro` failed in {dest} (exit {rc}); rerun `make smoke` to resume")
    problems = [] if targets else check_metrics(dest)
    if problems:
        raise SystemExit("smoke: metrics check failed:\n  " + "\n  ".join(problems))
    return {
        "scratch": str(dest),
        "prepare_s": round(t1 - t0, 2),
        "repro_s": round(t2 - t1, 2),
        "metrics_files": 0 if targets else len(metrics_files(dest)),
        "stage_times": times,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dir", type=Path, default=DEFAULT_DIR, help="scratch folder (default runs/smoke)")
    ap.add_argument("--profile", type=Path, default=PROFILE, help="params overlay (default params_smoke.yaml)")
    ap.add_argument("--fresh", action="store_true", help="delete the scratch first (a clean-clone run)")
    ap.add_argument("--targets", nargs="+", help="only these stages (and what they need); skips the metrics check")
    ap.add_argument("--print-params", action="store_true", help="print the merged params and exit")
    args = ap.parse_args(argv)
    if args.print_params:
        print(yaml.safe_dump(profile_params(REPO / "params.yaml", args.profile), sort_keys=False))
        return 0
    s = run_smoke(args.dir.resolve(), args.profile.resolve(), args.fresh, args.targets)
    print(
        f"smoke: dvc repro in {s['repro_s']:.1f} s (+{s['prepare_s']:.1f} s sync), "
        f"{s['metrics_files']} metrics files present and parsed -> {s['scratch']}"
    )
    if s["stage_times"]:
        print(f"smoke: slowest stages: {times_line(s['stage_times'])} ({s['scratch']}/stage_times.json)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

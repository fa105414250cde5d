"""Where an output came from: the git revision of the code that wrote it (every run folder and
metrics file records it). One home for what four modules used to do each their own way."""

from __future__ import annotations

import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent  # a path inside the repository that holds this code


def git_revision(cwd: str | Path | None = None) -> dict:
    """{'sha': HEAD or 'unknown', 'dirty': uncommitted changes to tracked files?} of the repository
    at cwd (default: the one holding this code)."""
    where = Path(cwd) if cwd is not None else HERE
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"sha": "unknown", "dirty": False}
    return {"sha": sha or "unknown", "dirty": bool(status)}


def git_sha(cwd: str | Path | None = None) -> str:
    """The same as one string: 'SHA', 'SHA-dirty' or 'unknown'."""
    rev = git_revision(cwd)
    return rev["sha"] + ("-dirty" if rev["dirty"] and rev["sha"] != "unknown" else "")


__all__ = ["git_revision", "git_sha"]

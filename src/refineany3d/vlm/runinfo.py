"""Self-describing run folders: every model folder carries run.json (resolved params, token ids,
prompt template, git SHA, data counts, what produced it, and the tiny-model label when it applies)."""

from __future__ import annotations

import hashlib
import json
import platform
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

from ..io.atomic import atomic_write_json
from ..provenance import git_sha

RUN_FILE = "run.json"


def to_jsonable(obj: Any) -> Any:
    if is_dataclass(obj):
        return asdict(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def fingerprint(*parts: Any) -> str:
    """sha256 of the JSON of the parts (config, sample ids, init path): the identity of a training run."""
    blob = json.dumps([to_jsonable(p) for p in parts], sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def write_run_info(folder: str | Path, info: dict) -> Path:
    """Write folder/run.json (atomic), adding the environment."""
    import torch
    import transformers

    env = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "transformers": transformers.__version__,
        "cuda": torch.cuda.is_available(),
        "git_sha": git_sha(),
    }
    path = Path(folder) / RUN_FILE
    atomic_write_json(path, {**{k: to_jsonable(v) for k, v in info.items()}, "environment": env}, indent=1)
    return path


def read_run_info(folder: str | Path) -> dict:
    path = Path(folder) / RUN_FILE
    return json.loads(path.read_text()) if path.is_file() else {}

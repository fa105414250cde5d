"""The one disk cache of remote-model answers (the semantic judges', the CoT captioner's and
composer's), so that a rerun or a Prefect retry asks nothing twice.

Format: `<cache_dir>/responses.jsonl`, one JSON object per line ({"key": ..., **record}),
appended under an exclusive `flock` and fsynced (safe for threads and for several shard
processes on one machine / a POSIX file system); a line torn by a kill is skipped on load (and
counted). The key is the caller's hash of everything that determines the answer; the record
holds no request headers and no API key.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import threading
from pathlib import Path

log = logging.getLogger(__name__)
CACHE_FILE = "responses.jsonl"


class ResponseCache:
    """Append-only JSONL of final answers, indexed in memory by key."""

    def __init__(self, cache_dir: str | os.PathLike) -> None:
        self.path = Path(cache_dir) / CACHE_FILE
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self.torn_lines = 0
        self._index = self._load()

    def _load(self) -> dict[str, dict]:
        index: dict[str, dict] = {}
        if not self.path.exists():
            return index
        with open(self.path, encoding="utf-8") as f:
            for line in f:
                try:
                    rec = json.loads(line)
                    index[rec["key"]] = rec
                except (json.JSONDecodeError, KeyError, TypeError):
                    self.torn_lines += 1
        if self.torn_lines:
            log.warning("%s: skipped %d unreadable line(s) (torn by a killed run?)", self.path, self.torn_lines)
        return index

    def __len__(self) -> int:
        return len(self._index)

    def get(self, key: str) -> dict | None:
        return self._index.get(key)

    def put(self, key: str, record: dict) -> None:
        """Append one record: a single write of one line under flock, then fsync."""
        rec = {"key": key, **record}
        line = (json.dumps(rec, allow_nan=False, separators=(",", ":")) + "\n").encode("utf-8")
        with self._lock, open(self.path, "ab") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)
        self._index[key] = rec

    def close(self) -> None:
        """Nothing to release (each put opens and closes the file); kept for `with`-style callers."""


__all__ = ["CACHE_FILE", "ResponseCache"]

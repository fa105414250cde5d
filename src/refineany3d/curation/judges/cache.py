"""Disk cache of judge answers, so that a rerun (or a Prefect retry) asks nothing twice.

Format: `<cache_dir>/responses.jsonl`, one JSON object per line, appended under an exclusive
`flock` (safe for threads and for several shard processes on one machine / a POSIX file
system); a line torn by a kill is skipped on load (and counted). The key is
sha256(ann_id, backend, model, prompt hash, sha256 of the crop pixels): a changed prompt,
model or crop asks again. Only final answers are stored: a valid judgment ("ok") or an
answer that never validated ("malformed"); transport failures are not, so a rerun retries
them. A record holds no request headers and no API key.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import threading
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from .base import Judge, JudgeOutcome, JudgeRequest, Judgment, prompt_hash

log = logging.getLogger(__name__)
CACHE_FILE = "responses.jsonl"
RAW_KEEP = 2000  # characters of the raw answer kept in a record


def cache_key(ann_id: int, backend: str, model: str, p_hash: str, image_sha256: str) -> str:
    blob = json.dumps([int(ann_id), backend, model, p_hash, image_sha256])
    return hashlib.sha256(blob.encode()).hexdigest()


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


def outcome_record(req: JudgeRequest, out: JudgeOutcome, backend: str, model: str, p_hash: str) -> dict:
    return {
        "v": 1,
        "ann_id": int(req.ann_id),
        "backend": backend,
        "model": model,
        "prompt_hash": p_hash,
        "image_sha256": req.image_sha256,
        "status": out.status,
        "judgment": out.judgment.model_dump() if out.judgment else None,
        "error": out.error,
        "raw": out.raw[:RAW_KEEP],
        "attempts": out.attempts,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def outcome_from_record(ann_id: int, rec: dict) -> JudgeOutcome:
    judgment = Judgment.model_validate(rec["judgment"]) if rec.get("judgment") else None
    return JudgeOutcome(
        ann_id,
        rec["status"],
        judgment,
        rec.get("error", ""),
        rec.get("raw", ""),
        int(rec.get("attempts", 1)),
        cached=True,
    )


class CachedJudge:
    """Wraps a backend: answers from the cache where it can, asks the backend for the rest and
    stores every final answer it gets (ok or malformed) before returning."""

    def __init__(self, inner: Judge, cache: ResponseCache) -> None:
        self.inner, self.cache = inner, cache
        self.backend, self.model = inner.backend, inner.model
        self.p_hash = prompt_hash()
        self.hits = self.misses = 0

    def _key(self, req: JudgeRequest) -> str:
        return cache_key(req.ann_id, self.backend, self.model, self.p_hash, req.image_sha256)

    def judge(self, requests: Sequence[JudgeRequest]) -> list[JudgeOutcome]:
        keys = [self._key(r) for r in requests]
        outcomes: list[JudgeOutcome | None] = [None] * len(requests)
        todo = []
        for i, (req, key) in enumerate(zip(requests, keys)):
            rec = self.cache.get(key)
            if rec is not None:
                outcomes[i] = outcome_from_record(req.ann_id, rec)
            else:
                todo.append(i)
        self.hits += len(requests) - len(todo)
        self.misses += len(todo)
        if todo:
            fresh = self.inner.judge([requests[i] for i in todo])
            for i, out in zip(todo, fresh):
                outcomes[i] = out
                if out.status != "unavailable":
                    self.cache.put(keys[i], outcome_record(requests[i], out, self.backend, self.model, self.p_hash))
        return outcomes  # type: ignore[return-value]

    def describe(self) -> dict:
        return {**self.inner.describe(), "cache_file": str(self.cache.path)}

    def close(self) -> None:
        self.inner.close()

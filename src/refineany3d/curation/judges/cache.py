"""Disk cache of judge answers, so that a rerun (or a Prefect retry) asks nothing twice.

The store is the project's one response cache (refineany3d.io.responses: `<cache_dir>/
responses.jsonl`, appended under flock; a torn line is skipped and counted). The key is
sha256(ann_id, backend, model, prompt hash, sha256 of the crop pixels): a changed prompt,
model or crop asks again. Only final answers are stored: a valid judgment ("ok") or an
answer that never validated ("malformed"); transport failures are not, so a rerun retries
them. A record holds no request headers and no API key.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from datetime import UTC, datetime

from ...io.responses import ResponseCache
from .base import Judge, JudgeOutcome, JudgeRequest, Judgment, prompt_hash

RAW_KEEP = 2000  # characters of the raw answer kept in a record


def cache_key(ann_id: int, backend: str, model: str, p_hash: str, image_sha256: str) -> str:
    blob = json.dumps([int(ann_id), backend, model, p_hash, image_sha256])
    return hashlib.sha256(blob.encode()).hexdigest()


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

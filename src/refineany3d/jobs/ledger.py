"""The auto-labeling job's ledger: which inbox images (by content hash) are done, claimed or failed.

SQLite in WAL mode, every state change one transaction (`BEGIN IMMEDIATE`, synchronous=FULL), so
a killed process leaves every committed change and none of a half-done one. The life of an item:

    (absent) --claim--> claimed --done--> done             (never claimed again)
                           |  \\--fail--> failed --claim--> claimed   (until max_attempts)
                           \\-- owner died / lease expired --claim--> claimed (taken over)

* A claim names its owner (host:pid:token). Another process claims an item only when it is new,
  failed (below max_attempts), or claimed by an owner that is gone: a dead pid on this host, or a
  claim older than `lease_s` (an owner on another host cannot be checked). So two runs at once
  never work on the same image, and an image claimed by a killed run is not lost.
* `done` is committed after the output file was written (atomically); a crash between the two
  leaves a complete output with a `claimed` row, which the next run recognises (`recover`)
  instead of processing the image again.
* Every transition is appended to `events` (claim, takeover, done, recovered, failed).

    led = Ledger("runs/autolabel/ledger.sqlite")
    if led.claim(digest, "img.jpg").ok: ...; led.done(digest, "outbox/img-abc.json")
"""

from __future__ import annotations

import os
import socket
import sqlite3
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

SCHEMA = """
CREATE TABLE IF NOT EXISTS items (
    digest     TEXT PRIMARY KEY,            -- sha256 of the image (+ sidecar, + depth map) bytes
    name       TEXT NOT NULL,               -- the image's file name in the inbox when it was claimed
    state      TEXT NOT NULL CHECK (state IN ('claimed', 'done', 'failed')),
    owner      TEXT,                        -- host:pid:token of the claiming process
    claimed_at REAL,
    done_at    REAL,
    attempts   INTEGER NOT NULL DEFAULT 0,  -- claims so far (1 = processed once)
    output     TEXT,                        -- the outbox file
    error      TEXT
);
CREATE TABLE IF NOT EXISTS events (
    id     INTEGER PRIMARY KEY AUTOINCREMENT,
    at     REAL NOT NULL,
    digest TEXT NOT NULL,
    event  TEXT NOT NULL,                   -- claim | takeover | done | recovered | failed
    owner  TEXT,
    detail TEXT
);
"""


@dataclass(frozen=True)
class Claim:
    """The answer of `Ledger.claim`: ok, or why not (done, busy, gave-up)."""

    ok: bool
    reason: str
    attempts: int = 0


def new_owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def owner_alive(owner: str | None) -> bool | None:
    """True / False for an owner on this host (its pid runs or not); None for another host."""
    try:
        host, pid, _ = (owner or "").rsplit(":", 2)
        pid_n = int(pid)
    except ValueError:
        return False
    if host != socket.gethostname():
        return None
    try:
        os.kill(pid_n, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Ledger:
    """One SQLite ledger file; one connection per instance (use one instance per thread)."""

    def __init__(
        self, path: str | Path, owner: str | None = None, lease_s: float = 3600.0, max_attempts: int = 3
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.owner, self.lease_s, self.max_attempts = owner or new_owner(), lease_s, max_attempts
        self.db = sqlite3.connect(self.path, timeout=60.0, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.executescript(SCHEMA)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Ledger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _event(self, digest: str, event: str, detail: str | None = None) -> None:
        self.db.execute(
            "INSERT INTO events (at, digest, event, owner, detail) VALUES (?, ?, ?, ?, ?)",
            (time.time(), digest, event, self.owner, detail),
        )

    def _transaction(self, fn):
        self.db.execute("BEGIN IMMEDIATE")
        try:
            out = fn()
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")
        return out

    def _stale(self, owner: str | None, claimed_at: float | None) -> bool:
        """A claim whose owner is gone: a dead pid on this host, or (another host) older than the lease."""
        alive = owner_alive(owner)
        if alive is None:
            return claimed_at is None or time.time() - claimed_at > self.lease_s
        return not alive

    def claim(self, digest: str, name: str) -> Claim:
        """Take the item for this owner, or say why not; one transaction."""

        def go() -> Claim:
            row = self.db.execute(
                "SELECT state, owner, claimed_at, attempts FROM items WHERE digest = ?", (digest,)
            ).fetchone()
            if row is None:
                self.db.execute(
                    "INSERT INTO items (digest, name, state, owner, claimed_at, attempts) "
                    "VALUES (?, ?, 'claimed', ?, ?, 1)",
                    (digest, name, self.owner, time.time()),
                )
                self._event(digest, "claim", name)
                return Claim(True, "new", 1)
            state, owner, claimed_at, attempts = row
            if state == "done":
                return Claim(False, "done", attempts)
            if state == "failed" and attempts >= self.max_attempts:
                return Claim(False, "gave-up", attempts)
            if state == "claimed" and not self._stale(owner, claimed_at):
                return Claim(False, "busy", attempts)
            event = "takeover" if state == "claimed" else "claim"
            self.db.execute(
                "UPDATE items SET state = 'claimed', owner = ?, claimed_at = ?, attempts = attempts + 1, "
                "name = ?, error = NULL WHERE digest = ?",
                (self.owner, time.time(), name, digest),
            )
            self._event(digest, event, f"{name} (was {state} by {owner})")
            return Claim(True, event, attempts + 1)

        return self._transaction(go)

    def _finish(self, digest: str, state: str, event: str, output: str | None, error: str | None) -> None:
        def go() -> None:
            cur = self.db.execute(
                "UPDATE items SET state = ?, done_at = ?, output = ?, error = ? "
                "WHERE digest = ? AND owner = ? AND state = 'claimed'",
                (state, time.time(), output, error, digest, self.owner),
            )
            if cur.rowcount != 1:
                raise RuntimeError(f"ledger {self.path}: item {digest[:12]} is not claimed by {self.owner}")
            self._event(digest, event, output or error)

        self._transaction(go)

    def done(self, digest: str, output: str, recovered: bool = False) -> None:
        """Mark a claimed item done (its output is written); `recovered`: found done after a crash."""
        self._finish(digest, "done", "recovered" if recovered else "done", output, None)

    def fail(self, digest: str, error: str) -> None:
        self._finish(digest, "failed", "failed", None, error[:2000])

    def state(self, digest: str) -> str | None:
        """claimed / done / failed, or None for an item never claimed."""
        row = self.db.execute("SELECT state FROM items WHERE digest = ?", (digest,)).fetchone()
        return row[0] if row else None

    def counts(self) -> dict[str, int]:
        rows = self.db.execute("SELECT state, COUNT(*) FROM items GROUP BY state").fetchall()
        return {"claimed": 0, "done": 0, "failed": 0, **dict(rows)}

    def rows(self, state: str | None = None) -> list[dict]:
        q = "SELECT digest, name, state, owner, claimed_at, done_at, attempts, output, error FROM items"
        cur = self.db.execute(q + (" WHERE state = ?" if state else "") + " ORDER BY name", (state,) if state else ())
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, r)) for r in cur.fetchall()]

    def events(self, digest: str | None = None) -> list[dict]:
        q = "SELECT at, digest, event, owner, detail FROM events"
        cur = self.db.execute(q + (" WHERE digest = ?" if digest else "") + " ORDER BY id", (digest,) if digest else ())
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, r)) for r in cur.fetchall()]


__all__ = ["Claim", "Ledger", "new_owner", "owner_alive"]

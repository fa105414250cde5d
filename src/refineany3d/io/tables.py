"""Parquet tables written atomically (temp + rename): a killed writer leaves the old file or none.
The one home of the stages' table writer (filter, semantic filter, perturb, CoT)."""

from __future__ import annotations

import io
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .atomic import atomic_write_bytes


def parquet_bytes(table: pa.Table) -> bytes:
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def write_parquet(table: pa.Table, path: str | Path) -> Path:
    """Write a table atomically; returns the path."""
    return atomic_write_bytes(path, parquet_bytes(table))


__all__ = ["parquet_bytes", "write_parquet"]

"""The shared pieces the corpus relies on, tested directly: umask-respecting atomic writes, URL
redaction, integer ids, and the temp-file sweep."""

from __future__ import annotations

import os
import stat

import pytest

from refineany3d.errors import redact_url
from refineany3d.io.atomic import atomic_write_text, remove_temp_files
from refineany3d.io.omni3d import as_id


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_follow_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        p = atomic_write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == mode


def test_remove_temp_files_only_takes_the_writers_temp_files(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / ".x.json.k3j2.tmp").write_text("half")
    (tmp_path / "keep.tmp").write_text("not ours: no leading dot")
    assert remove_temp_files(tmp_path) == 1 and (tmp_path / "keep.tmp").is_file()


@pytest.mark.parametrize(
    "text, shown",
    [
        ("vllm:http://user:pw@host/v1", "vllm:http://user:***@host/v1"),
        ("https://token@host:8000/v1 failed", "https://***@host:8000/v1 failed"),
        ("http://host:8000/v1", "http://host:8000/v1"),
    ],
)
def test_redact_url(text, shown):
    assert redact_url(text) == shown


def test_ids_are_integers():
    assert as_id(7) == 7 and as_id(7.0) == 7
    for bad in ("7", "abc", True, 7.5, None, float("nan")):
        with pytest.raises(ValueError, match="must be an integer"):
            as_id(bad)

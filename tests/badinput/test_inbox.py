"""The bad-input corpus for the auto-labeling job's inbox (refineany3d.jobs.inbox.process_item, what
flows/autolabel.py runs per image): each corrupted inbox item ends in a DataError naming the file
and the record, and writes nothing to the outbox; the good item is labeled."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from refineany3d.config import AutolabelConfig
from refineany3d.errors import DataError
from refineany3d.jobs.inbox import process_item, scan_inbox

from .corpus import H, K, W, truncated_jpeg, truncated_png, write_png

PRED = {
    "category_name": "car",
    "bbox": [60.0, 45.0, 40.0, 30.0],
    "center_cam": [0.5, 0.75, 10.0],
    "dimensions": [1.6, 1.5, 3.9],
    "pose": np.eye(3).tolist(),
    "score": 0.9,
}


def make_inbox(root: Path) -> Path:
    inbox = root / "inbox"
    write_png(inbox / "a.png")
    (inbox / "a.json").write_text(json.dumps({"K": K, "predictions": [PRED]}))
    return inbox


def run_item(root: Path) -> dict:
    inbox = root / "inbox"
    (item,), _ = scan_inbox(inbox)
    return process_item(item, inbox, root / "outbox", root / "work", "always-ok", AutolabelConfig())


def sidecar(inbox: Path, **changes) -> None:
    raw = json.loads((inbox / "a.json").read_text())
    raw.update(changes)
    (inbox / "a.json").write_text(json.dumps(raw))


CASES = {
    "truncated PNG": (lambda i: truncated_png(i / "a.png"), ("a.png", "truncated PNG")),
    "truncated JPEG": (lambda i: truncated_jpeg(i / "a.png"), ("a.png", "truncated JPEG")),
    "text file named .png": (lambda i: (i / "a.png").write_text("not a picture\n"), ("a.png", "not a readable image")),
    "sidecar not JSON": (lambda i: (i / "a.json").write_text('{"K": [1, 2'), ("a.json", "JSON")),
    "sidecar without K": (lambda i: (i / "a.json").write_text(json.dumps({"predictions": [PRED]})), ("a.json", "'K'")),
    "K not 3x3": (lambda i: sidecar(i, K=[[1, 0], [0, 1]]), ("a.json", "K", "3x3")),
    "both objects and predictions": (lambda i: sidecar(i, objects=[]), ("a.json", "exactly one of")),
    "2D boxes without a depth map": (
        lambda i: (i / "a.json").write_text(
            json.dumps({"K": K, "objects": [{"category": "car", "bbox2D": [1, 2, 30, 40]}]})
        ),
        ("a.json", "depth"),
    ),
    "inverted 2D box": (
        lambda i: (i / "a.json").write_text(
            json.dumps({"K": K, "depth": "a_depth.npy", "objects": [{"category": "car", "bbox2D": [30, 2, 1, 40]}]})
        ),
        ("a.json", "objects[0]", "x2 >= x1"),
    ),
    "prediction behind the camera": (
        lambda i: sidecar(i, predictions=[dict(PRED, center_cam=[0.5, 0.75, -10.0])]),
        ("predictions", "behind"),
    ),
}


def test_the_good_item_is_labeled(tmp_path):
    make_inbox(tmp_path)
    r = run_item(tmp_path)
    assert r["objects"] == 1 and Path(r["output"]).is_file()
    out = json.loads(Path(r["output"]).read_text())
    assert out["images"][0]["width"] == W and out["images"][0]["height"] == H and len(out["annotations"]) == 1


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_bad_item_names_file_and_record_and_writes_nothing(tmp_path, name):
    corrupt, words = CASES[name]
    corrupt(make_inbox(tmp_path))
    with pytest.raises(DataError) as e:
        run_item(tmp_path)
    for w in words:
        assert w in str(e.value), f"{w!r} not in {e.value}"
    assert not (tmp_path / "outbox").exists() or not any((tmp_path / "outbox").iterdir())

"""Stage evaluate_heldout: the nuScenes frames converted and scored once; a missing model is
skipped and named, never silently dropped."""

from __future__ import annotations

import json

import pytest

from refineany3d.config import Params
from refineany3d.experiments.heldout import run_heldout

from .io.test_mmdet3d import INFO

pytestmark = pytest.mark.skipif(not INFO.is_file(), reason=f"real nuScenes fixture not found: {INFO}")


def test_heldout_scores_every_backend_on_the_same_samples(tmp_path):
    p = Params.from_dict(
        {"heldout": {"nuscenes_info": str(INFO), "backends": ["geometric", "always-ok", "models/nope"]}}
    )
    res = run_heldout(p, tmp_path / "nuscenes.json", tmp_path / "heldout.json", progress=False)
    rows = res["rows"]["nuscenes"]
    assert set(rows) == {"geometric", "always-ok"} and res["skipped_backends"] == ["models/nope"]
    assert rows["geometric"]["n"] == rows["always-ok"]["n"] == res["accounting"]["samples"] > 0
    assert rows["always-ok"]["DirAcc"] == pytest.approx(100 / 3, abs=1.0)
    assert json.loads((tmp_path / "heldout.json").read_text())["accounting"]["annotations_in"] == 84

"""benchmarks/vlm_probe.py end to end on the tiny fixture: a CoT-mixed probe trains through the
pipeline's own Stage 1 + 2, decodes val with and without the CoT, and merges its row by name."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).resolve().parents[2] / "benchmarks" / "vlm_probe.py"


def load_probe():
    spec = importlib.util.spec_from_file_location("vlm_probe", PROBE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_probe_with_cot_share_scores_both_decodings(vlm_data, tmp_path, monkeypatch):
    probe, out = load_probe(), tmp_path / "probe.json"
    argv = ["vlm_probe", "--subset", "all", "--steps", "2", "--vision-depth", "1", "--vision-hidden", "32"]
    argv += ["--side", "64", "--val", "3", "--threads", "1", "--cot-share", "0.5", "--cot", str(vlm_data["cot"])]
    argv += ["--samples", str(vlm_data["samples"]), "--crops", str(vlm_data["crops"])]
    argv += ["--work", str(tmp_path / "work"), "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    probe.main()
    runs = json.loads(out.read_text())["runs"]
    (name,) = runs
    row = runs[name]
    assert name == "all_d1_w32_s64_2steps_cot0.5_seed0"
    assert row["steps"] == 2 and row["n_val"] == sum(row["true_counts"].values()) == 3
    assert 0 <= row["dir_acc"] <= 100 and row["cot_share"] == 0.5
    w = row["with_cot"]
    assert 0 <= w["full_acc"] <= w["dir_acc"] <= 100 and 0 <= w["valid_rate"] <= 1
    assert set(w["cot_quality"]) >= {"distinct_sentence_share"}

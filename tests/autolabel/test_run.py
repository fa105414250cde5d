"""The autolabel stage's library function on a tiny generated synthetic set: outputs in both
Omni3D formats, every annotation lifted or rejected with a reason, the labels close to GT with
exact depth and worse with the degraded depth."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from refineany3d.autolabel.run import autolabel_files
from refineany3d.config import AutolabelConfig, DegradeConfig
from refineany3d.io import load_omni3d, load_results

EXACT = DegradeConfig(scale_sigma=0.0, far_bias=0.0, noise_rel=0.0, edge_blur_px=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    from refineany3d.synth import generate, resolve_preset

    root = tmp_path_factory.mktemp("synth_room")
    generate(root, resolve_preset("tiny"), seed=7, workers=1, regimes=("room", "street"), progress=False)
    return root


def run(tiny: Path, out: Path, degrade: DegradeConfig) -> dict:
    files = sorted((tiny / "Omni3D").glob("*_test.json"))
    cfg = AutolabelConfig(image_root=str(tiny), degrade=degrade)
    return autolabel_files(cfg, files, sorted((tiny / "Omni3D").glob("*_train.json")), tiny, out, progress=False)


def test_outputs_are_a_dataset_json_and_a_results_json_with_full_accounting(tiny, tmp_path):
    s = run(tiny, tmp_path, EXACT)
    for name, f in s["files"].items():
        assert (
            f["labels"] + f["rejects"]
            == f["annotations"]
            == len(load_omni3d(tiny / "Omni3D" / f"{name}.json").annotations)
        )
        labels = load_omni3d(tmp_path / f"{name}.json")  # validates corners against centre / dims / R
        preds, skipped = load_results(tmp_path / f"{name}_results.json")
        assert not skipped and len(preds) == len(labels.annotations) == f["labels"]
        assert all(a["autolabel"]["labeler"] == "autolabel-depth-lift" for a in labels.annotations)
        assert all(r for r in f["reject_reasons"])
    assert json.loads((tmp_path / "summary.json").read_text())["labels"] == s["labels"] > 0


def test_degraded_depth_makes_worse_labels_than_exact_depth(tiny, tmp_path):
    exact = run(tiny, tmp_path / "exact", EXACT)
    noisy = run(tiny, tmp_path / "noisy", DegradeConfig(scale_sigma=0.3, seed=1))
    for name in exact["files"]:
        e, n = exact["files"][name]["quality"], noisy["files"][name]["quality"]
        assert e["depth_rel_err_median"] < 0.15
        assert n["depth_rel_err_mean"] > e["depth_rel_err_mean"]

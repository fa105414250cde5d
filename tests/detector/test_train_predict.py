"""The detector end to end on a tiny generated synthetic set: a couple of training steps, then
predictions in the Omni3D results format, with every 2D box accounted for."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from refineany3d.config import DetectorConfig
from refineany3d.detector.data import read_objects
from refineany3d.detector.model import load_detector
from refineany3d.detector.predict import predict_files
from refineany3d.detector.train import expand_globs, train_detector
from refineany3d.io import load_omni3d, load_results

TINY = dict(crop_size=16, width=[4, 4, 8, 8], embed_dim=4, hidden=16, epochs=2, batch_size=16, threads=2)


@pytest.fixture(scope="module")
def street(tmp_path_factory) -> Path:
    from refineany3d.synth import generate, resolve_preset

    root = tmp_path_factory.mktemp("synth_street")
    generate(root, resolve_preset("tiny"), seed=5, workers=1, regimes=("street",), progress=False)
    return root


@pytest.fixture(scope="module")
def trained(street, tmp_path_factory) -> dict:
    cfg = DetectorConfig(
        train=[str(street / "Omni3D/*_train.json")],
        val=[str(street / "Omni3D/*_val.json")],
        image_root=str(street),
        **TINY,
    )
    out = tmp_path_factory.mktemp("detector")
    run = train_detector(cfg, expand_globs(cfg.train), expand_globs(cfg.val), street, out, progress=False)
    return {"cfg": cfg, "dir": out, "run": run}


def test_every_annotation_is_a_row_or_a_counted_reject(street):
    files = expand_globs([str(street / "Omni3D/*_train.json")])
    table = read_objects(files, street, crop_size=16, max_truncation=0.5)
    n_in = sum(len(load_omni3d(f).annotations) for f in files)
    assert len(table) + len(table.rejects) == n_in
    assert len(table) > 10 and table.crops.shape[1:] == (20, 20, 3)
    assert all(r["reason"] for r in table.rejects)


def test_training_writes_a_loadable_checkpoint_and_a_run_record(trained):
    run = trained["run"]
    assert run["train"]["objects"] > 10 and len(run["history"]) == 2
    assert all(np.isfinite(sum(h["loss"].values())) for h in run["history"])
    assert run["final_val"]["n"] > 0
    model, priors, ckpt = load_detector(trained["dir"])
    assert ckpt["labels"] == "gt" and "car" in priors.names
    assert json.loads((trained["dir"] / "run.json").read_text())["params"]["crop_size"] == 16


def test_predictions_are_valid_omni3d_results_with_the_gt_box_ids(trained, street, tmp_path):
    files = expand_globs([str(street / "Omni3D/*_test.json")])
    s = predict_files(trained["dir"], trained["cfg"], files, street, tmp_path, progress=False)
    preds, skipped = load_results(tmp_path / files[0].name)  # validates every record
    assert not skipped and len(preds) == s["files"][files[0].stem]["predictions"] > 0
    anns = {a["id"]: a for a in load_omni3d(files[0]).annotations}
    assert all(p["ann_id"] in anns and p["category_name"] == anns[p["ann_id"]]["category_name"] for p in preds)
    assert all(0 < p["score"] <= 1 and p["depth"] > 0 for p in preds)
    x, y, w, h = preds[0]["bbox"]
    np.testing.assert_allclose([x, y, x + w, y + h], anns[preds[0]["ann_id"]]["bbox2D_tight"], atol=1e-6)
    assert s["files"][files[0].stem]["predictions"] + s["files"][files[0].stem]["skipped"] == len(anns)

"""The retrain stage's library function on a tiny generated set: auto-labels and the refine
stage's refined labels (a real, trivial backend, so they are known) -> two detectors per seed ->
test predictions."""

from __future__ import annotations

import json

import pytest

from refineany3d.autolabel.run import autolabel_files
from refineany3d.config import AutolabelConfig, DetectorConfig, RefineConfig
from refineany3d.detector.retrain import retrain
from refineany3d.errors import DataError
from refineany3d.io import load_omni3d, load_results
from refineany3d.refine.files import refine_autolabels

TINY = dict(crop_size=16, width=[4, 4, 8, 8], embed_dim=4, hidden=16, epochs=1, batch_size=16, threads=2)


@pytest.fixture(scope="module")
def labelled(tmp_path_factory) -> dict:
    from refineany3d.synth import generate, resolve_preset

    root = tmp_path_factory.mktemp("synth_retrain")
    generate(root, resolve_preset("tiny"), seed=9, workers=1, regimes=("street",), progress=False)
    train = sorted((root / "Omni3D").glob("*_train.json"))
    al = root / "autolabels"
    autolabel_files(AutolabelConfig(image_root=str(root)), train, train, root, al, progress=False)
    return {"root": root, "train": train, "al": al}


def test_retrain_on_auto_labels_and_refined_auto_labels(labelled, tmp_path):
    root = labelled["root"]
    cfg = DetectorConfig(
        train=[str(root / "Omni3D/*_train.json")], val=[str(root / "Omni3D/*_val.json")], image_root=str(root), **TINY
    )
    test = sorted((root / "Omni3D").glob("*_test.json"))
    refined = tmp_path / "refined"
    lines = refine_autolabels(labelled["al"], labelled["train"], root, "always-ok", RefineConfig(), refined)
    s = retrain(
        cfg,
        labelled["al"],
        refined,
        test,
        root,
        tmp_path / "data",
        progress=False,
        model_root=tmp_path / "models",
        seeds=[0, 3],
    )
    name = labelled["train"][0].stem
    raw = load_omni3d(labelled["al"] / f"{name}.json")
    refined_ds = load_omni3d(refined / f"{name}.json")
    assert [a["id"] for a in refined_ds.annotations] == [a["id"] for a in raw.annotations]
    assert all(a["refine"]["tokens"] == ["<depth_ok>"] for a in refined_ds.annotations)  # always-ok: nothing moves
    assert lines[name]["moved"] == 0 and lines[name]["first_ok_pct"] == 100.0
    assert s["seeds"] == [0, 3]
    for seed in (0, 3):
        for labels in ("autolabel", "refined"):
            assert (tmp_path / "models" / f"seed{seed}" / f"detector_{labels}" / "detector.pt").is_file()
            preds, _ = load_results(tmp_path / "data" / f"seed{seed}" / f"detections_{labels}" / test[0].name)
            row = s[f"seed{seed}"][labels]
            assert len(preds) == row["predictions"] > 0 and all(p["detector"].endswith(f"[{labels}]") for p in preds)
            assert row["train"]["objects"] > 0 and row["seed"] == seed
    w0 = load_results(tmp_path / "data" / "seed0" / "detections_autolabel" / test[0].name)[0]
    w3 = load_results(tmp_path / "data" / "seed3" / "detections_autolabel" / test[0].name)[0]
    assert [p["center_cam"] for p in w0] != [p["center_cam"] for p in w3]  # another seed, another detector
    assert json.loads((tmp_path / "data" / "retrain.json").read_text())["refined"] == str(refined)


def test_retrain_names_a_missing_refined_label_file(labelled, tmp_path):
    root = labelled["root"]
    cfg = DetectorConfig(train=[str(root / "Omni3D/*_train.json")], image_root=str(root), **TINY)
    with pytest.raises(DataError, match="no label file for .*_train.json") as e:
        retrain(cfg, labelled["al"], tmp_path / "empty", [], root, tmp_path / "data", progress=False)
    assert "empty" in str(e.value)

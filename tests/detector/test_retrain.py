"""The retrain stage's library function on a tiny generated set: auto-labels -> refined labels ->
two detectors -> test predictions, with a real (trivial) backend so the refined labels are known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from refineany3d.autolabel.run import autolabel_files
from refineany3d.config import AutolabelConfig, DetectorConfig
from refineany3d.detector.retrain import refined_dataset, retrain
from refineany3d.io import Omni3DDataset, load_omni3d, load_results, make_prediction
from refineany3d.io.omni3d import annotation_box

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
    s = retrain(
        cfg,
        "always-ok",
        labelled["al"],
        test,
        root,
        tmp_path / "data",
        progress=False,
        model_root=tmp_path / "models",
        seeds=[0, 3],
    )
    name = labelled["train"][0].stem
    raw = load_omni3d(labelled["al"] / f"{name}.json")
    refined = load_omni3d(tmp_path / "data" / "autolabels_refined" / f"{name}.json")
    assert [a["id"] for a in refined.annotations] == [a["id"] for a in raw.annotations]
    assert all(a["refine"]["tokens"] == ["<depth_ok>"] for a in refined.annotations)  # always-ok: nothing moves
    assert s["refine_labels"][name]["moved"] == 0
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
    assert json.loads((tmp_path / "data" / "retrain.json").read_text())["backend"] == "always-ok"


def test_refined_dataset_moves_each_label_to_its_refined_box_and_needs_all_of_them(labelled):
    labels = load_omni3d(labelled["al"] / f"{labelled['train'][0].stem}.json")
    preds = []
    for a in labels.annotations:
        b = annotation_box(a)
        preds.append(
            make_prediction(
                a["image_id"],
                a["category_id"],
                a["category_name"],
                b.with_depth(b.depth * 1.1),
                1.0,
                np.array([0, 0, 10, 10]),
                ann_id=a["id"],
                refine={"tokens": ["<depth_farther><step_small>"]},
            )
        )
    out, info = refined_dataset(labels, preds)
    assert info["moved"] == len(labels.annotations)
    assert out.annotations[0]["center_cam"][2] == pytest.approx(1.1 * labels.annotations[0]["center_cam"][2])
    with pytest.raises(Exception, match="no refined prediction"):
        refined_dataset(labels, preds[1:])
    assert isinstance(out, Omni3DDataset)

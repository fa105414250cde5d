"""Stage train_real (refineany3d.experiments.real_training): the mixed model and its synthetic-only
twin are trained at the same budget and scored on the same held-out objects, references beside."""

from __future__ import annotations

import json

import pytest

from refineany3d.config import Params
from refineany3d.experiments.real_training import paired_ci, run_real_training, verdict

from .decision.conftest import TINY, build_kitti_samples


@pytest.fixture(scope="module")
def samples(tmp_path_factory, kitti_roots) -> dict:
    return build_kitti_samples(kitti_roots, tmp_path_factory.mktemp("real_training_samples"))


def tiny_params(samples: dict) -> Params:
    path, root = samples["datasets"]["pr653"]
    entry = [{"dataset": str(path), "image_root": str(root)}]
    return Params.from_dict(
        {
            "decision": TINY,
            "real_training": {
                "sources": entry,
                "test": entry,
                "samples_per_epoch": 48,
                "epochs": 1,
                "seeds": [0],
                "standard_max_objects": 2,
            },
            "refine3d": {"splits": {"standard": entry}},
        }
    )


def test_twins_share_the_budget_and_the_test_objects(samples, tmp_path):
    paths = {k: samples[k] for k in ("samples", "crops")}
    paths.update(real_samples=samples["samples"], real_crops=samples["crops"], reference=None)
    res = run_real_training(tiny_params(samples), paths, tmp_path / "models", tmp_path / "m.json", progress=False)
    assert json.loads((tmp_path / "m.json").read_text())["verdicts"] == res["verdicts"]
    assert set(res["rows"]) == {"geometric", "synthetic_seed0", "mixed_seed0", "sim2real_aug_seed0"}
    syn, mix = res["runs"]["synthetic_seed0"], res["runs"]["mixed_seed0"]
    assert syn["train"]["samples"] == mix["train"]["samples"] == 48  # equal budget
    assert syn["val"] == mix["val"]  # the same validation objects select both
    assert syn["extra"] is None and mix["extra"]["train_rows"] == 12  # 25 % of 48
    n_real = res["rows"]["geometric"]["real_test"]["n"]
    assert all(r["real_test"]["n"] == n_real for r in res["rows"].values())
    assert set(res["verdicts"]) == {"mixed", "sim2real_aug"}
    assert res["runs"]["sim2real_aug_seed0"]["extra"] is None
    ci = res["paired_minus_synthetic_DirAcc"]["mixed"]["0"]["real_test"]
    assert ci["lo"] <= ci["delta"] <= ci["hi"] and ci["objects"] == res["accounting"]["real_test"]["objects"]
    assert res["accounting"]["standard"]["scored_objects"] == 2
    assert (tmp_path / "models" / "mixed_seed0" / "decision.pt").is_file()
    from refineany3d.experiments.real_training import run_twin_splits
    from stages.train_real import summary_line

    ts = run_twin_splits(tiny_params(samples), tmp_path / "models", tmp_path / "t.json", splits=("standard",))
    assert set(ts["rows"]) == {"synthetic_seed0", "mixed_seed0", "sim2real_aug_seed0"}
    assert set(ts["paired_minus_synthetic_DirAcc"]) == {"mixed", "sim2real_aug"}
    assert ts["paired_minus_synthetic_DirAcc"]["mixed"]["0"]["standard"]["objects"] == 2

    assert summary_line(res, tmp_path / "m.json").startswith("train_real (CNN stand-in): real test DirAcc, mean of 1")


def test_a_gain_counts_only_when_every_seed_shows_it():
    import numpy as np

    a, b = np.zeros(20), np.ones(20)
    assert paired_ci(a, b, 0) == {"delta": 100.0, "lo": 100.0, "hi": 100.0, "objects": 20}
    up, flat = {"real_test": {"lo": 1.0, "hi": 5.0}}, {"real_test": {"lo": -1.0, "hi": 5.0}}
    assert verdict({"0": up, "1": up}).startswith("gain")
    assert verdict({"0": up, "1": flat}).startswith("no significant")


def test_a_variant_names_decision_augment_keys():
    with pytest.raises(ValueError, match="variants.bad"):
        Params.from_dict({"real_training": {"variants": {"bad": {"no_such_key": 1}}}})
    with pytest.raises(ValueError, match="noise_sd"):
        Params.from_dict({"real_training": {"variants": {"loud": {"noise_sd": 2.0}}}})

"""Training writes a reproducible run folder whose recorded validation scores are what the
torch backend measures on the same (held-out, rendered) samples."""

import json

import numpy as np
import pytest

from refineany3d.config import DecisionConfig
from refineany3d.decision.data import read_samples, render_row, split_by_annotation
from refineany3d.decision.train import table_actions, train_decision
from refineany3d.errors import DataError
from refineany3d.experiments.refine3d import first_step_metrics
from refineany3d.refine.backends import TorchDecider
from refineany3d.refine.base import Query

from .conftest import TINY


def test_run_folder_records_params_git_and_history(trained_model):
    run = json.loads((trained_model["dir"] / "run.json").read_text())
    assert (trained_model["dir"] / "decision.pt").is_file()
    assert run["params"]["input_size"] == 64 and run["params"]["augment"]["hflip"] is True
    assert len(run["git"]["sha"]) == 40 or run["git"]["sha"] == "unknown"
    assert [h["epoch"] for h in run["history"]] == [1, 2]
    assert run["train"]["samples"] + run["val"]["samples"] == trained_model["n"]
    assert "stand-in for the VLM" in run["note"]
    cal = run["best"]["calibration"]  # fitted on the validation split: it can only raise DirAcc + FullAcc there
    assert cal["after"]["DirAcc"] + cal["after"]["FullAcc"] >= cal["before"]["DirAcc"] + cal["before"]["FullAcc"]
    assert (cal["after"]["DirAcc"], cal["after"]["FullAcc"]) == (run["best"]["DirAcc"], run["best"]["FullAcc"])


def test_recorded_val_scores_match_the_torch_backend(trained_model):
    t = read_samples(trained_model["samples"], trained_model["crops"], ["train"])
    _, va = split_by_annotation(t.ann_id, TINY["val_fraction"], 0)
    val = t.subset(va)
    dummy = dict(box=None, K=None, transform=None)
    queries = [Query(render_row(val, i, None, None), **dummy) for i in range(len(val))]
    decisions = TorchDecider(trained_model["dir"]).decide(queries)
    m = first_step_metrics([d.action for d in decisions], table_actions(val))
    best = trained_model["run"]["best"]
    assert (m["DirAcc"], m["FullAcc"], m["n"]) == (best["DirAcc"], best["FullAcc"], best["n"])
    assert np.array_equal(m["confusion_action"], best["confusion_action"])


def test_training_needs_samples_of_the_splits(kitti_samples, tmp_path):
    with pytest.raises(DataError, match="no samples of splits"):
        train_decision(
            DecisionConfig(**{**TINY, "splits": ["val"]}),
            kitti_samples["samples"],
            tmp_path,
            kitti_samples["crops"],
            progress=False,
        )


def test_mix_in_gives_the_extra_rows_their_share_at_an_unchanged_budget(kitti_samples):
    from refineany3d.decision.train import mix_in

    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    tr, _ = split_by_annotation(t.ann_id, 0.3, 0)
    mixed, rows = mix_in(t, tr, t, 0.25, seed=0)
    n_extra = int(round(0.25 * len(tr)))
    assert len(rows) == len(tr)  # the epoch length (the budget) does not change
    assert int((rows >= len(t)).sum()) == n_extra and rows.max() < len(mixed)
    assert set(rows[rows < len(t)].tolist()) <= set(tr.tolist())  # no validation row leaks in
    again = mix_in(t, tr, t, 0.25, seed=0)[1]
    np.testing.assert_array_equal(rows, again)

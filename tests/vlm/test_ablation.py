"""The tiny-scale ablation (refineany3d.experiments.vlm_ablation): each row changes one choice, the
budget is the same for every row, and the orderings are judged per seed."""

from __future__ import annotations

from dataclasses import asdict, replace

import pytest

from refineany3d.config import ABLATION_ROWS, VLMAblationConfig, VLMConfig, VLMRecipeConfig
from refineany3d.experiments.vlm_ablation import check_orderings, row_config, run_ablation

BUDGET = VLMAblationConfig(seeds=[0], stage1_steps=1, stage2_steps=2, eval_samples=4)
COT_RECIPE = replace(VLMRecipeConfig(), stage2=replace(VLMRecipeConfig().stage2, cot_share=1.0))


def flat(cfg: VLMConfig) -> dict:
    out = {}

    def walk(node, prefix=""):
        for k, v in node.items():
            walk(v, f"{prefix}{k}.") if isinstance(v, dict) else out.__setitem__(prefix + k, v)

    walk(asdict(cfg))
    return out


@pytest.mark.parametrize("row", [r for r in ABLATION_ROWS if r != "default"])
def test_each_row_changes_one_choice_of_the_resolved_recipe_on_the_same_budget(row):
    model = VLMConfig() if row != "no_cot" else VLMConfig(recipe="from_scratch", from_scratch=COT_RECIPE)
    base = flat(row_config(model, "default", 0, BUDGET))
    changed = flat(row_config(model, row, 0, BUDGET))
    diff = {k for k in base if base[k] != changed[k]}
    expected = {
        "plain_text": {"token_scheme"},
        "joint_tokens": {"token_scheme"},
        "init_random": {"token_init"},
        "init_anchor": {"token_init"},
        "no_stage1": {"stage1.skip"},
        "no_cot": {"use_cot", "infer_use_cot"},
        "with_cot": {"stage2.cot_share"},
        "vision_frozen": {"stage2.unfreeze_vision"},
    }[row]
    assert diff - {k for k in diff if k.startswith("from_scratch.")} == expected
    again = flat(row_config(model, row, 0, BUDGET).resolved())  # training resolves the recipe again
    assert again == changed and again["stage2.max_steps"] == 2 and again["recipe"] == "from_scratch"


def test_every_row_trains_at_the_budgets_lr_and_zero_keeps_the_recipes():
    for row in ("default", "vision_frozen"):
        assert row_config(VLMConfig(), row, 1, BUDGET).resolved().stage2.lr == BUDGET.stage2_lr == 3e-4
    recipe_lr = VLMConfig().resolved().stage2.lr
    assert recipe_lr == 1e-4  # the full recipe's lr: lower than the short budget's
    assert row_config(VLMConfig(), "default", 0, replace(BUDGET, stage2_lr=0.0)).stage2.lr == recipe_lr
    with pytest.raises(ValueError, match="stage2_lr"):
        VLMAblationConfig(stage2_lr=-1e-4)


def test_the_cot_rows_are_refused_where_they_would_repeat_default():
    with pytest.raises(ValueError, match="no_cot"):
        row_config(VLMConfig(), "no_cot", 0, BUDGET)  # the tiny recipe trains no CoT already
    with pytest.raises(ValueError, match="with_cot"):
        row_config(VLMConfig(from_scratch=COT_RECIPE), "with_cot", 0, BUDGET)
    assert "no_cot" not in VLMAblationConfig().rows and "with_cot" in VLMAblationConfig().rows


def test_an_ordering_holds_only_when_every_seed_shows_it():
    runs = {
        "default": {0: {"DirAcc": 60.0, "FullAcc": 40.0}, 1: {"DirAcc": 50.0, "FullAcc": 30.0}},
        "no_cot": {0: {"DirAcc": 55.0, "FullAcc": 35.0}, 1: {"DirAcc": 52.0, "FullAcc": 31.0}},
    }
    (o,) = check_orderings(runs)
    assert o["worse"] == "no_cot" and o["diff_per_seed"] == [5.0, -2.0]
    assert o["holds_on_mean"] and not o["holds_every_seed"]


def test_unknown_rows_are_an_error():
    with pytest.raises(ValueError, match="vlm_ablation.rows"):
        VLMAblationConfig(rows=["default", "no_vision"])


def test_two_rows_train_and_score_on_the_same_val_samples(vlm_data, tmp_path):
    budget = VLMAblationConfig(rows=["default", "no_stage1", "with_cot"], seeds=[0], stage1_steps=1, stage2_steps=1)
    cfg = VLMConfig(batch_size=4, max_cot_tokens=8, decode_batch_size=8)
    rec = run_ablation(cfg, budget, vlm_data["samples"], vlm_data["cot"], vlm_data["crops"], tmp_path)
    rows = rec["rows"]
    assert set(rows) == {"default", "no_stage1", "with_cot"} and rec["recipe"] == "from_scratch"
    assert {r["seeds"]["0"]["n"] for r in rows.values()} == {rec["budget"]["val_samples"]} != {0}
    assert all(0 <= r["DirAcc"] <= 100 for r in rows.values())
    assert [r["seeds"]["0"]["cot"] for r in rows.values()] == [False, False, True]  # decoded as trained
    assert "cot_quality" in rows["with_cot"]["seeds"]["0"] and "cot_quality" not in rows["default"]["seeds"]["0"]
    assert {r["seeds"]["0"]["steps"] for r in rows.values()} == {1}  # the budget, not the recipe's epochs
    claims = [o["claim"] for o in rec["orderings"]]
    assert claims[0].startswith("training on the CoT") and claims[1].startswith("stage 1")
    assert rec["orderings"][0]["better"] == "with_cot" and list(tmp_path.iterdir()) == []

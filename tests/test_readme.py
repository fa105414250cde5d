"""The README's results block is what the committed metrics give (refineany3d.report.readme)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from refineany3d.report.readme import END, START, results_block, splice

REPO = Path(__file__).resolve().parents[1]


def test_the_readme_results_are_the_committed_metrics():
    readme = (REPO / "README.md").read_text()
    assert START in readme and END in readme
    assert (
        splice(readme, results_block(REPO / "metrics")) == readme
    ), "README results differ from metrics/: run `python -m refineany3d.report.readme`"


def test_a_missing_metrics_file_says_so_and_never_shows_a_number(tmp_path):
    block = results_block(tmp_path)
    assert "closed_set.json is missing" in block and "ceilings.json is missing" in block
    assert "|" not in block and "AP3D 3" not in block  # no table, no number without its file


def test_the_block_follows_the_metrics(tmp_path):
    cs = {
        "before": {"overall": {"AP3D": 30.0}, "per_dataset": {"A": 30.0}},
        "depth_before": {"rel_err_median": 0.1},
        "backends": {
            "x": {
                "backend": "scene-fusion",
                "after": {"overall": {"AP3D": 34.5}},
                "delta": {"AP3D": 4.5, "per_dataset": {"A": 4.5}},
                "delta_ci": {"overall": {"lo": 2.0, "hi": 7.0}, "A": {"lo": 2.0, "hi": 7.0}, "n_boot": 500},
                "depth_after": {"rel_err_median": 0.08},
                "iou_change": {"improved_pct": 40, "worsened_pct": 10},
            }
        },
    }
    (tmp_path / "closed_set.json").write_text(json.dumps(cs))
    block = results_block(tmp_path)
    assert "| scene-fusion | 34.5 | +4.50 [+2.00, +7.00] | +4.50 [+2.00, +7.00] | 0.08 | 40 / 10 |" in block
    with pytest.raises(ValueError):
        splice("no markers here", block)


def test_the_seed_grid_line_counts_every_cross_fitting_and_model_seed():
    from refineany3d.report.readme import seed_grid, seed_grid_lines

    def row(x, room, table):
        return {"delta": {"AP3D": x, "per_dataset": {"SynthRoom": room, "SynthTabletop": table}}}

    cs = {
        "backends": {
            "gainhead:models/gain_head/seed0.json": row(3.0, 2.0, 0.0),
            "gainhead:models/gain_head/seed1.json": row(2.0, 1.0, 0.0),
            "gainhead:models/gain_head_cf1/seed0.json": row(1.0, -0.5, 0.0),
            "fusion:models/fusion.json": row(9.0, 9.0, 9.0),  # not a gain-head seed
            "gainhead:models/gain_head/plans_seed0.json": row(5.0, 4.0, 0.0),  # the other head: its own line
            "gainhead:models/gain_head_cf1/plans_seed0.json": row(4.0, 3.0, 1.0),
        }
    }
    assert sorted(seed_grid(cs)) == [(0, 0), (0, 1), (1, 0)]
    assert sorted(seed_grid(cs, plans=True)) == [(0, 0), (1, 0)]
    steps, plans = seed_grid_lines(cs)
    assert (
        plans.startswith("* Gain head with scene plans over 2 cross-fitting x 1 model seeds") and "mean +4.50" in plans
    )
    line = steps
    assert "2 cross-fitting x 2 model seeds" in line and "mean +2.00" in line and "min +1.00" in line
    assert "cf1/s0 +1.00" in line and "SynthRoom 2 up / 0 never moved / 1 down" in line
    assert "SynthTabletop 0 up / 3 never moved / 0 down" in line
    assert seed_grid_lines({"backends": {}}) == []


def test_the_input_information_line_and_table_show_each_sub_datasets_r2():
    from refineany3d.report.build import information_table
    from refineany3d.report.readme import information_lines

    cell = lambda r2: {"r2_test": r2, "median_abs_test": 0.1}  # noqa: E731
    info = {
        "fit_on": "val",
        "scored_on": "test",
        "SynthRoom": {
            "n_val": 30,
            "n_test": 60,
            "median_abs_test_none": 0.12,
            **{
                k: cell(v)
                for k, v in zip(
                    ("category", "dims_prior", "category+dims", "box2d", "scene", "scene+all"),
                    (0.03, -0.01, 0.09, 0.02, 0.51, 0.54),
                )
            },
        },
    }
    (line,) = information_lines(info)
    assert "SynthRoom category 0.03, log(dims / prior) -0.01, both 0.09, 2D box vs projection 0.02" in line
    assert "scene fusion's move 0.51" in line
    html = information_table(info)
    assert "SynthRoom (n 60)" in html and "0.51" in html and "0.12" in html
    assert information_lines(None) == [] and information_table(None) == ""


def test_the_probe_line_shows_each_configurations_accuracy_beside_chance():
    from refineany3d.report.readme import probe_lines

    run = {"subset": "large", "chance_pct": 53.0, "vision_depth": 4, "vision_hidden": 128, "side": 128, "steps": 1500}
    scored = {**run, "dir_acc": 70.0, "refine3d": {"standard": {"DirAcc": 71.0, "FullAcc": 50.0}}}
    (line,) = probe_lines({"runs": {"a": {**run, "dir_acc": 90.0}, "b": scored}})
    assert "large (chance 53.0), vision 4 x 128, 128 px, 1500 steps, seed 0: 90.0;" in line
    assert "seed 0: 70.0 (Refine3D DirAcc / FullAcc: standard 71.0 / 50.0)" in line
    (line,) = probe_lines({"runs": {"c": {**run, "dir_acc": 75.0, "lr": 1e-4, "seed": 1}}})
    assert "1500 steps, lr 0.0001, seed 1: 75.0" in line
    assert probe_lines(None) == [] and probe_lines({"runs": {}}) == []


def test_the_refine3d_lines_say_a_cap_and_a_skipped_spec():
    from refineany3d.report.readme import refine3d_lines

    row = lambda n: {"DirAcc": 80.0, "FullAcc": 50.0, "DepthErr": 0.2, "n": n}  # noqa: E731
    r = {"cnn": {"standard": row(4499)}, "vlm": {"standard": row(432), "kitti_real": row(270)}}
    conf = {
        "backends": {"vlm": {"standard": {"max_objects": 48}, "kitti_real": {"max_objects": 48}}},
        "skipped_backends": [
            "vlm:models/refiner (decides as vlm-nocot:models/refiner, scored above)",
            "m.onnx (optional, absent)",
        ],
    }
    lines = refine3d_lines(r, conf)
    assert lines[1] == "  cnn: standard 80.0 / 50.0 / 0.2."
    assert lines[2].endswith("(at most 48 objects a split: n 432 / 270).")
    assert lines[3] == (
        "  Not scored: vlm:models/refiner (decides as vlm-nocot:models/refiner, scored above); "
        "m.onnx (optional, absent)."
    )
    bare = refine3d_lines(r)  # without the confusion file: no cap, no skip line
    assert len(bare) == 3 and bare[2] == "  vlm: standard 80.0 / 50.0 / 0.2; kitti_real 80.0 / 50.0 / 0.2."


def test_the_val_chosen_backend_can_be_the_plan_head(tmp_path):
    from refineany3d.report.html import best_val_backend, ranked_closed_set

    def rec(ap):
        return {"val_AP3D_gain_head": {"AP3D": ap}}

    gh = {"seeds": {"0": rec(45.0)}, "plans_seeds": {"0": rec(45.2)}}
    (tmp_path / "gain_head.json").write_text(json.dumps(gh))
    (tmp_path / "fusion.json").write_text(json.dumps({"val_AP3D_fusion": {"AP3D": 44.4}}))
    assert best_val_backend(tmp_path) == "gain-head-plans"
    rows = {
        "gainhead:models/gain_head/seed0.json": {"backend": "gain-head (gain_head/seed0.json)", "delta": {"AP3D": 4.0}},
        "fusion:models/fusion.json": {"backend": "scene-fusion (fusion.json)", "delta": {"AP3D": 5.0}},
        "gainhead:models/gain_head/plans_seed0.json": {
            "backend": "gain-head-plans (gain_head/plans_seed0.json)",
            "delta": {"AP3D": 3.0},
        },
    }
    order = list(ranked_closed_set({"backends": rows}, lead="gain-head-plans")["backends"])
    assert order == ["gainhead:models/gain_head/plans_seed0.json", "fusion:models/fusion.json", rows and order[2]]
    assert order[2] == "gainhead:models/gain_head/seed0.json"


def test_a_row_scored_against_another_detector_is_marked():
    from refineany3d.report.readme import closed_set_lines, stale_mark

    def row(name, after, delta):
        return {
            "backend": name,
            "after": {"overall": {"AP3D": after}},
            "delta": {"AP3D": delta, "per_dataset": {"SynthRoom": delta}},
            "depth_after": {"rel_err_median": 0.06},
        }

    cs = {
        "before": {"overall": {"AP3D": 36.12}, "per_dataset": {"SynthRoom": {}}},
        "depth_before": {"rel_err_median": 0.07},
        "backends": {"a": row("fresh", 40.0, 3.88), "b": row("older", 39.0, 3.22)},  # 35.78 + 3.22
    }
    assert stale_mark(cs["backends"]["a"], 36.12) == "" and stale_mark(cs["backends"]["b"], 36.12) == " (†)"
    text = "\n".join(closed_set_lines(cs))
    assert "| fresh |" in text and "| older (†) |" in text and "35.78, not 36.12" in text


def test_visual_head_lines_give_each_kind_its_own_line():
    from refineany3d.report.readme import visual_head_label, visual_head_lines, visual_kind

    assert visual_head_label("vgainhead:models/visual_head_cf1/plans_seed2.json") == "cf1/s2"
    assert visual_head_label("vgainhead:models/visual_head/seed0.json") == "cf0/s0"
    assert visual_kind("vgainhead:models/visual_head/plans_seed0.json") == "plans"
    assert visual_kind("vgainhead:models/visual_head/seed0.json") == "steps"
    depth = {"depth_before": {"rel_err_median": 0.1}, "depth_after": {"rel_err_median": 0.08}}
    row = lambda d: {"delta": {"AP3D": d, "per_dataset": {"A": d}}, **depth}  # noqa: E731
    r3d = {"backend": "x", "splits": {"standard": {"DirAcc": 90.0, "FullAcc": 80.0, "DepthErr": 0.1}}}
    ev = {
        "closed_set": {
            "vgainhead:models/visual_head/seed0.json": row(1.0),
            "vgainhead:models/visual_head/plans_seed0.json": row(2.0),
        },
        "refine3d": r3d,
    }
    seeds = {"0": {"val_AP3D_visual_head": {"AP3D": 40.0}, "configurations_tried": 12}}
    vh = {"cnn": "c.onnx", "val_AP3D_detector": {"AP3D": 38.0}, "seeds": seeds, "plans_seeds": seeds}
    steps, plans = visual_head_lines(vh, ev)
    assert "seed<s>.json" in steps and "+1.00" in steps and "standard 90.0 / 80.0" in steps
    assert (
        "plans_seed<s>.json" in plans
        and "+2.00" in plans
        and "Refine3D (seed 0, boxes without a detector score) not run" in plans
    )
    assert "down 20.0..20.0 %, 1 of 1 models >= 20 %" in plans

"""flows.smoke: the params overlay (nested config sections merge, plain values replace, unknown
keys are errors) and the scratch sync (source files only; the checkout's dvc.lock stays out)."""

from __future__ import annotations

import pytest

from flows.smoke import apply_overlay, metrics_files, profile_params, source_files

from .flowkit import REPO


def test_overlay_merges_sections_and_replaces_values():
    base = {"vlm": {"model": "tiny", "stage1": {"lr": 0.005, "max_steps": 0}}, "kitti": {"roots": {"a": "x", "b": "y"}}}
    out = apply_overlay(base, {"vlm": {"stage1": {"max_steps": 2}}, "kitti": {"roots": {"a": "z"}}})
    assert out["vlm"] == {"model": "tiny", "stage1": {"lr": 0.005, "max_steps": 2}}  # a config section: merged
    assert out["kitti"]["roots"] == {"a": "z"}  # a plain mapping value: replaced whole
    assert base["vlm"]["stage1"]["max_steps"] == 0  # the base is not modified


def test_an_unknown_overlay_key_is_an_error():
    with pytest.raises(ValueError, match=r"params\.vlm\.stage1\.max_stepz: not a key"):
        apply_overlay({}, {"vlm": {"stage1": {"max_stepz": 2}}})
    with pytest.raises(ValueError, match="params.nonsense"):
        apply_overlay({}, {"nonsense": {}})


def test_the_scratch_gets_source_files_but_not_the_lock_or_outputs():
    names = source_files(REPO)
    assert "flows/pipeline.py" in names and "params_smoke.yaml" in names
    assert not {"dvc.lock", "params.yaml", "dvc.yaml"} & set(names)  # the scratch has its own (prepare)
    assert not [n for n in names if n.startswith(("data/", "models/", ".venv/", "runs/"))]
    assert metrics_files(REPO)  # the smoke run checks each of these


def test_the_demo_profile_extends_the_smoke_profile():
    """params_demo.yaml applies after params_smoke.yaml: its own keys win, the smoke's others stay."""
    demo = profile_params(REPO / "params.yaml", REPO / "params_demo.yaml")
    smoke = profile_params(REPO / "params.yaml", REPO / "params_smoke.yaml")
    assert demo["data"]["preset"] == "demo" and smoke["data"]["preset"] == "tiny"
    assert demo["decision"]["epochs"] > smoke["decision"]["epochs"]
    assert demo["vlm"]["stage1"]["max_steps"] == smoke["vlm"]["stage1"]["max_steps"]  # from the smoke profile
    assert "extends" not in demo


def test_a_run_is_timed_per_stage_and_its_output_passes_through(tmp_path, capfd):
    import sys

    from flows.smoke import timed_run, times_line

    script = (
        "import sys, time\n"
        "for name, t in (('data', 0.3), ('train_decision', 0.6)):\n"
        "    print(f\"Running stage '{name}':\", flush=True)\n"
        "    sys.stdout.write('bar 50%\\r'); sys.stdout.flush(); time.sleep(t)\n"
        "print('Stage \\'export\\' didn\\'t change, skipping')\n"
        "sys.exit(3)\n"
    )
    rc, times = timed_run([sys.executable, "-c", script], tmp_path)
    assert rc == 3 and list(times) == ["data", "train_decision"]  # only stages that ran
    assert 0.25 <= times["data"] < times["train_decision"] and times["train_decision"] >= 0.55
    assert "bar 50%\r" in capfd.readouterr().out  # progress bars pass through unbuffered
    assert times_line(times, top=1).startswith("train_decision 1 s, 1 more")


def upstream(stages: dict, targets: list[str]) -> set[str]:
    """The stages `dvc repro TARGETS` runs: the targets and every stage whose outs they depend on."""
    producer = {}
    for name, st in stages.items():
        for o in st.get("outs", []) + st.get("metrics", []):
            producer[next(iter(o)) if isinstance(o, dict) else o] = name
    seen, todo = set(), list(targets)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for d in stages[name].get("deps", []):
            todo += [p for o, p in producer.items() if d == o or d.startswith(o + "/")]
    return seen


def test_the_demo_drops_only_what_it_names_and_skips_the_comparison_models():
    """The scratch dvc.yaml of the demo lacks the profile's `unused` paths, so its targets no longer
    pull in the comparison trainings; the smoke profile's is the checkout's, verbatim."""
    import yaml

    from flows.smoke import profile_unused, scratch_dvc_yaml

    assert scratch_dvc_yaml(REPO, REPO / "params_smoke.yaml") == (REPO / "dvc.yaml").read_text()
    full = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    demo = yaml.safe_load(scratch_dvc_yaml(REPO, REPO / "params_demo.yaml"))["stages"]
    targets = ["evaluate_refine3d", "evaluate_closed_set"]
    skipped = upstream(full, targets) - upstream(demo, targets)
    assert {"train_coupled", "train_camaware", "train_gain_head_cf1", "crossfit_seed1"} <= skipped
    assert {"train_decision", "train_gain_head", "calibrate_fusion", "calibrate_gate"} <= upstream(demo, targets)
    for stage, paths in profile_unused(REPO / "params_demo.yaml").items():
        assert not set(paths) & set(demo[stage]["deps"]) and set(paths) & set(full[stage]["deps"])
        assert demo[stage]["cmd"] == full[stage]["cmd"]


def test_an_unused_path_that_the_stage_does_not_name_is_an_error():
    from flows.smoke import pruned_stages

    stages = {"a": {"cmd": "x", "deps": ["d1"], "outs": ["o1", {"o2": {"cache": False}}]}}
    assert pruned_stages(stages, {"a": ["d1", "o2"]}, "p.yaml")["a"] == {"cmd": "x", "deps": [], "outs": ["o1"]}
    with pytest.raises(ValueError, match=r"p.yaml: unused.a: \['zz'\] are neither"):
        pruned_stages(stages, {"a": ["zz"]}, "p.yaml")
    with pytest.raises(ValueError, match="unused.b: no such stage"):
        pruned_stages(stages, {"b": ["d1"]}, "p.yaml")

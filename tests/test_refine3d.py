"""Refine3D metric definitions on hand-built cases, and the benchmark on the real KITTI frames."""

import json
from pathlib import Path

import numpy as np
import pytest

from refineany3d.actions import ALL_ACTIONS, SLOTS
from refineany3d.cli import main
from refineany3d.config import FilterConfig, PerturbConfig, Refine3DConfig
from refineany3d.experiments.refine3d import (
    build_test_set,
    depth_error,
    evaluate_refine3d,
    first_step_metrics,
    score_backend,
)
from refineany3d.io import kitti_root_to_omni3d, save_omni3d
from refineany3d.refine.backends import make_decider

CS, CM, CL, FS, FM, FL, OK = ALL_ACTIONS


def test_first_step_metrics_hand_built():
    target = [CS, CM, FL, OK, OK]
    pred = [CS, CL, FL, OK, FS]  # right, direction-only, right, right (ok needs no magnitude), wrong
    m = first_step_metrics(pred, target)
    assert (m["DirAcc"], m["FullAcc"], m["n"]) == (80.0, 60.0, 5)
    conf = np.array(m["confusion_action"])
    assert conf.sum() == 5 and conf[1, 2] == 1 and conf[6, 3] == 1 and np.trace(conf) == 3
    assert np.array(m["confusion_direction"]).tolist() == [[2, 0, 0], [0, 1, 1], [0, 0, 1]]
    assert depth_error([10.0, 12.0], [10.5, 12.0], [2.0, 1.0]) == pytest.approx(0.125)
    with pytest.raises(ValueError):
        first_step_metrics(pred, target[:2])


@pytest.fixture(scope="module")
def kitti(kitti_roots, tmp_path_factory):
    d = tmp_path_factory.mktemp("kitti")
    entries = []
    for name, root in kitti_roots.items():
        save_omni3d(kitti_root_to_omni3d(root, name=name), d / f"{name}.json")
        entries.append({"dataset": str(d / f"{name}.json"), "image_root": str(root)})
    return {"dir": d, "entries": entries}


@pytest.fixture(scope="module")
def test_set(kitti):
    return build_test_set(kitti["entries"], FilterConfig(), PerturbConfig(), seed=0)


def test_samples_are_stratified_and_accounted(test_set):
    acc = test_set.accounting
    assert acc["annotations_in"] == 41 and acc["annotations_in"] == acc["filtered_out"] + acc["eligible"]
    assert acc["eligible"] == acc["objects"] + acc["objects_rejected"] + acc["not_sampled"]
    assert acc["samples"] + acc["samples_rejected"] == 9 * acc["objects"] and acc["objects"] >= 4
    per_slot = np.bincount([s.slot for s in test_set.samples], minlength=9)
    assert per_slot.min() == per_slot.max() == acc["objects"]  # no rejects on these frames: one sample per slot
    for s in test_set.samples:
        gt = test_set.objects[s.obj].gt
        assert s.target == SLOTS[s.slot].action
        assert (s.box.depth - gt.depth) / gt.s_obj == pytest.approx(s.r)


def test_oracle_is_perfect_and_always_ok_scores_the_share_of_ok(test_set):
    m = score_backend(test_set, make_decider("oracle"))
    assert (m["DirAcc"], m["FullAcc"], m["DepthErr"]) == (100.0, 100.0, 0.0)
    m = score_backend(test_set, make_decider("always-ok"))
    ok_share = 100.0 * np.mean([s.target == OK for s in test_set.samples])
    assert m["DirAcc"] == m["FullAcc"] == pytest.approx(ok_share, abs=0.01) and m["mean_calls"] == 1
    assert m["DepthErr"] == pytest.approx(np.mean([abs(s.r) for s in test_set.samples]), abs=1e-4)
    r1, r2 = (score_backend(test_set, make_decider("random", seed=5)) for _ in range(2))
    assert r1["confusion_action"] == r2["confusion_action"]


def test_bench_cli_and_evaluate_stage_outputs(kitti, tmp_path):
    e = kitti["entries"][0]
    assert (
        main(
            [
                "bench",
                "refine3d",
                "--dataset",
                e["dataset"],
                "--image-root",
                e["image_root"],
                "--model",
                "geometric",
                "--out",
                str(tmp_path / "b.json"),
                "--seed",
                "1",
            ]
        )
        == 0
    )
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["backend"] == "geometric-fit" and b["n"] == 9 * b["accounting"]["objects"] and 0 <= b["DirAcc"] <= 100
    cfg = Refine3DConfig(
        splits={"kitti_real": kitti["entries"], "pr653": kitti["entries"][:1]},
        backends=["always-ok", "geometric", "models/missing.int8.onnx"],
        optional=["models/missing.int8.onnx"],
    )
    table = evaluate_refine3d(
        cfg, FilterConfig(), PerturbConfig(), tmp_path / "metrics", tmp_path / "plots", progress=False
    )
    on_disk = json.loads((tmp_path / "metrics" / "refine3d.json").read_text())
    assert on_disk == table and set(table) == {"always-ok", "geometric-fit"}
    assert set(table["always-ok"]) == {"kitti_real", "pr653"}
    cell = table["always-ok"]["kitti_real"]
    assert set(cell) == {"DirAcc", "FullAcc", "DepthErr", "n", "per_class"}
    assert sum(c["n"] for c in cell["per_class"].values()) == cell["n"]  # every sample in exactly one class row
    assert set(cell["per_class"]) <= {"Car", "Pedestrian", "Cyclist", "other"}
    conf = json.loads((tmp_path / "metrics" / "refine3d_confusion.json").read_text())
    assert (
        conf["skipped_backends"] == ["models/missing.int8.onnx (optional, absent)"] and len(conf["action_labels"]) == 7
    )
    assert sorted(p.name for p in (tmp_path / "plots").glob("*.png")) == [
        "confusion_always-ok.png",
        "confusion_geometric-fit.png",
    ]


def test_backend_max_objects_scores_a_slow_backend_on_whole_objects(kitti, tmp_path):
    """The cap keeps every slot of the chosen objects (n = 9 x cap minus their rejects), leaves the
    other backends on the full split, is recorded, and a cap on an unknown spec is a config error."""
    cfg = Refine3DConfig(
        splits={"kitti_real": kitti["entries"]},
        backends=["always-ok", "geometric"],
        backend_max_objects={"geometric": 2},
        optional=["vlm-nocot:models/missing"],
    )
    table = evaluate_refine3d(cfg, FilterConfig(), PerturbConfig(), tmp_path / "m", tmp_path / "p", progress=False)
    conf = json.loads((tmp_path / "m" / "refine3d_confusion.json").read_text())["backends"]
    full, capped = table["always-ok"]["kitti_real"]["n"], table["geometric-fit"]["kitti_real"]["n"]
    assert 9 * 2 - 2 <= capped <= 9 * 2 < full
    assert (
        conf["geometric-fit"]["kitti_real"]["max_objects"] == 2
        and conf["always-ok"]["kitti_real"]["max_objects"] is None
    )
    with pytest.raises(ValueError, match="backend_max_objects"):
        Refine3DConfig(backends=["always-ok"], backend_max_objects={"geometric": 2})


def test_optional_vlm_spec_is_skipped_when_its_folder_is_missing(kitti, tmp_path):
    cfg = Refine3DConfig(
        splits={"k": kitti["entries"][:1]},
        backends=["always-ok", "vlm-nocot:models/missing"],
        optional=["vlm-nocot:models/missing"],
    )
    evaluate_refine3d(cfg, FilterConfig(), PerturbConfig(), tmp_path / "m", tmp_path / "p", progress=False)
    conf = json.loads((tmp_path / "m" / "refine3d_confusion.json").read_text())
    assert conf["skipped_backends"] == ["vlm-nocot:models/missing (optional, absent)"]


def test_a_spec_that_decides_as_an_earlier_one_is_skipped_with_the_reason():
    from refineany3d.experiments.refine3d import make_backends

    built, skipped = make_backends(Refine3DConfig(backends=["always-ok", "random", "always-ok"]))
    assert [spec for spec, _, _ in built] == ["always-ok", "random"]
    assert skipped == ["always-ok (decides as always-ok, scored above)"]  # one table row per decider name


def test_a_second_model_that_shares_a_decider_name_gets_a_row_of_its_own(monkeypatch):
    import refineany3d.refine.backends as backends
    from refineany3d.experiments.refine3d import make_backends

    class Named:
        name = "decision-cnn-onnx"  # the coupled model is a decision-cnn-onnx too

    monkeypatch.setattr(backends, "make_decider", lambda spec, threads=2, seed=0: Named())
    specs = ["models/decision.onnx", "models/decision_coupled.onnx", "models/decision.onnx"]
    built, skipped = make_backends(Refine3DConfig(backends=specs))
    assert [row for _, _, row in built] == ["decision-cnn-onnx", "decision-cnn-onnx:decision_coupled"]
    assert skipped == ["models/decision.onnx (decides as models/decision.onnx, scored above)"]


class SceneRecorder:
    """A non-visual, scene-aware test backend: records what each prepare_image call sees, answers ok."""

    name = "scene-recorder-test"
    needs_image = False

    def __init__(self):
        self.calls = []

    def prepare_image(self, objects):
        self.calls.append([(o.box.depth, o.score, o.dataset, o.image_size, o.K.tobytes()) for o in objects])

    def decide(self, queries):
        from refineany3d.refine.base import Decision

        return [Decision(OK) for _ in queries]


def test_scene_rounds_score_every_sample_once_with_its_neighbours_perturbed(test_set):
    from refineany3d.experiments.refine3d import scene_rounds

    rounds = scene_rounds(test_set, seed=0)
    flat = [i for r in rounds for i in r]
    assert sorted(flat) == list(range(len(test_set.samples)))  # every sample in exactly one round
    images = [{test_set.objects[test_set.samples[i].obj].image_path for i in r} for r in rounds]
    assert all(len(im) == 1 for im in images)  # a round is one image
    assert all(len({test_set.samples[i].obj for i in r}) == len(r) for r in rounds)  # each object once a round
    multi = [r for r in rounds if len(r) > 1]
    assert multi and any(len({test_set.samples[i].slot for i in r}) > 1 for r in multi)  # not one slot for all
    rec = SceneRecorder()
    m = score_backend(test_set, rec, scene_score=0.4, seed=0)
    assert m["scene_rounds"] and m["scene_score"] == 0.4 and m["n"] == len(test_set.samples)
    assert len(rec.calls) == len(rounds) and sum(len(c) for c in rec.calls) == len(test_set.samples)
    for call in rec.calls:
        assert {(s, ds != "", size, k) for _, s, ds, size, k in call} == {(0.4, True, call[0][3], call[0][4])}
    assert "scene_rounds" not in score_backend(test_set, make_decider("always-ok"), scene_score=0.4)  # visual: alone


def test_scene_fusion_moves_boxes_only_in_scene_rounds(test_set):
    from refineany3d.refine.backends.fusion import FusionDecider
    from refineany3d.refine.fusion import DatasetFusion, FusionModel
    from refineany3d.refine.scene import GroundPrior

    names = {o.dataset for o in test_set.objects}
    model = FusionModel({n: DatasetFusion(GroundPrior(1.65, 0.1)) for n in names}, None, {})
    decider = FusionDecider.__new__(FusionDecider)
    decider.model = model
    alone = score_backend(test_set, decider)  # no scene: no plan, never moves
    assert alone["mean_calls"] == 1 and "scene_rounds" not in alone
    scene = score_backend(test_set, decider, scene_score=0.5, seed=0)
    assert scene["scene_rounds"] and scene["mean_calls"] > 1  # the ground plane moved some boxes
    assert scene["DirAcc"] > alone["DirAcc"]  # the moves go the right way more often than not


def test_bench_cli_scores_a_fusion_file_in_scene_rounds(kitti, test_set, tmp_path, capsys):
    from refineany3d.refine.fusion import DatasetFusion, FusionModel
    from refineany3d.refine.scene import GroundPrior

    names = {o.dataset for o in test_set.objects}
    path = tmp_path / "fusion.json"
    path.write_text(json.dumps(FusionModel({n: DatasetFusion(GroundPrior(1.65, 0.1)) for n in names}).to_json()))
    e = kitti["entries"][0]
    args = ["bench", "refine3d", "--dataset", e["dataset"], "--image-root", e["image_root"]]
    args += ["--model", f"fusion:{path}", "--out", str(tmp_path / "f.json"), "--scene-score", "0.7"]
    assert main(args) == 0
    r = json.loads((tmp_path / "f.json").read_text())
    assert r["backend"] == "scene-fusion" and r["scene_rounds"] and r["scene_score"] == 0.7
    assert "in scene rounds" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:  # a score outside (0, 1): argparse's usage error
        main(args[:-1] + ["1.5"])
    assert exit_info.value.code == 2 and "must lie in (0, 1)" in capsys.readouterr().err


def test_the_cot_stage_scores_only_the_cot_backends_with_their_own_caps(monkeypatch, tmp_path):
    import argparse

    import refineany3d.experiments.refine3d as r3
    from refineany3d.config import Params
    from stages.evaluate import refine3d_cot_experiment

    seen = {}

    def fake_evaluate(cfg, filter_cfg, perturb_cfg, metrics, plots, name="refine3d"):
        seen.update(cfg=cfg, name=name, plots=plots)
        return {"vlm-tiny:refiner_cot:cot": {}}

    monkeypatch.setattr(r3, "evaluate_refine3d", fake_evaluate)
    args = argparse.Namespace(metrics=tmp_path / "m", plots=tmp_path / "p")
    params = Params.from_yaml(Path(__file__).resolve().parents[1] / "params.yaml")
    line = refine3d_cot_experiment(params, args)
    cfg = seen["cfg"]
    assert seen["name"] == "refine3d_cot" and seen["plots"] == tmp_path / "p" / "refine3d_cot"
    assert cfg.backends == params.refine3d.cot_backends and cfg.optional == []
    assert set(cfg.backend_max_objects) <= set(cfg.backends)  # the other backends' caps are not carried
    assert "refine3d_cot.json" in line
    from dataclasses import replace

    empty = replace(params, refine3d=replace(params.refine3d, cot_backends=[], backend_max_objects={}))
    assert "skipped" in refine3d_cot_experiment(empty, args)

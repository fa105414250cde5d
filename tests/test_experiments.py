"""The downstream experiments (refineany3d.experiments) end to end on a tiny generated synthetic
set, with real backends (geometric fitting, always-ok, random) and predictions made from the GT
boxes with known errors, so every number has an expected value or direction."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from refineany3d.config import AutolabelConfig, CoupledConfig, ExperimentsConfig, FilterConfig, PerturbConfig
from refineany3d.detector.encoding import rotation_from
from refineany3d.geometry import Box3D
from refineany3d.io import annotation_box, load_omni3d, make_prediction, save_results

GROUPS = {"Omni3D_Out": ["SynthStreet"], "Omni3D_In": ["SynthRoom"]}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    from refineany3d.synth import generate, resolve_preset

    root = tmp_path_factory.mktemp("synth_exp")
    generate(root, resolve_preset("tiny"), seed=11, workers=1, regimes=("street", "room"), progress=False)
    return root


def noisy_predictions(ds_path: Path, seed: int, depth_only: bool = False) -> list[dict]:
    """A prediction per visible GT box: depth x (1 + N(0, 0.12)); unless depth_only, also dims and yaw."""
    rng = np.random.default_rng(seed)
    out = []
    for ann in load_omni3d(ds_path).annotations:
        box = annotation_box(ann)
        if box is None or ann["bbox2D_tight"][0] < 0:
            continue
        b = box.with_depth(box.depth * (1 + rng.normal(0, 0.12)))
        if not depth_only:
            R = rotation_from(box.R[:, 1], rng.normal(0, 0.2), b.center) @ np.eye(3)
            b = Box3D(b.center, box.dims * np.exp(rng.normal(0, 0.1, 3)), R)
        out.append(
            make_prediction(
                ann["image_id"],
                ann["category_id"],
                ann["category_name"],
                b,
                float(rng.uniform(0.2, 1)),
                np.asarray(ann["bbox2D_tight"]),
                ann_id=ann["id"],
                detector="test-noise",
            )
        )
    return out


@pytest.fixture(scope="module")
def setup(tiny, tmp_path_factory) -> dict:
    work = tmp_path_factory.mktemp("exp")
    det = work / "detections"
    for f in sorted((tiny / "Omni3D").glob("*_test.json")) + sorted((tiny / "Omni3D").glob("*_val.json")):
        save_results(noisy_predictions(f, 1), det / f.name)
    cfg = ExperimentsConfig(
        test=[str(tiny / "Omni3D/*_test.json")],
        image_root=str(tiny),
        backends=["geometric", "always-ok"],
        optional=["models/missing.onnx"],
        convergence_backends=["random", "always-ok"],
        groups=GROUPS,
        gallery=3,
        gallery_backend="geometric",
        chunk=16,
    )
    return {"work": work, "det": det, "cfg": cfg, "metrics": work / "metrics", "plots": work / "plots"}


@pytest.fixture(scope="module")
def closed(setup) -> dict:
    from refineany3d.experiments.closed_set import run_closed_set

    return run_closed_set(setup["cfg"], setup["det"], setup["metrics"], setup["plots"], progress=False)


def test_closed_set_before_after_and_bookkeeping(closed, setup):
    before = closed["before"]["overall"]["AP3D"]
    assert 0 < before < 100 and set(closed["before"]["per_dataset"]) == {"SynthStreet", "SynthRoom"}
    ok = closed["backends"]["always-ok"]
    assert ok["after"]["overall"] == closed["before"]["overall"] and ok["delta"]["AP3D"] == 0
    assert ok["termination"]["exit_1st_call_pct"] == 100 and ok["termination"]["mean_calls"] == 1
    geo = closed["backends"]["geometric"]
    t = geo["termination"]
    assert t["exit_1st_call_pct"] + t["exit_2nd_call_pct"] + t["exit_later_pct"] + t["cap_pct"] == pytest.approx(
        100, abs=0.2
    )
    assert geo["stand_in"] and geo["change"]["improved_pct"] + geo["change"]["worsened_pct"] + geo["change"][
        "unchanged_pct"
    ] == pytest.approx(100, abs=0.2)
    assert closed["kitti_before"]["loose"]["Car"]["3d_R40"]["moderate"] is not None
    for name in ("depth_only_gt_boxes", "detector_boxes"):
        assert sum(map(sum, geo["shift"][name]["confusion_direction"])) == geo["shift"][name]["n"] > 0
    factors = geo["shift"]["error_factors"]
    assert list(factors)[0] == "depth only" and len({f["n"] for f in factors.values()}) == 1
    assert (
        factors["all (the detector's box)"]["n"] == geo["shift"]["detector_boxes_by_domain"]["in_training_domain"]["n"]
    )
    dom = geo["shift"]["detector_boxes_by_domain"]  # every matched detector box in exactly one part
    assert (
        dom["in_training_domain"]["n"] + dom["occluded_truncated_or_small"]["n"] == geo["shift"]["detector_boxes"]["n"]
    )
    assert (
        json.loads((setup["metrics"] / "closed_set.json").read_text())["backends"].keys() == closed["backends"].keys()
    )


def test_closed_set_writes_plot_data_and_gallery(closed, setup):
    csv = (setup["plots"] / "experiments" / "depth_error_vs_distance.csv").read_text().splitlines()
    assert csv[0] == "dataset,bin,variant,err,n" and any(",detector," in r for r in csv)
    assert (setup["plots"] / "experiments" / "per_category_ap.csv").is_file()
    items = json.loads((setup["plots"] / "gallery" / "gallery.json").read_text())
    assert 0 < len(items) <= 3 and all((setup["plots"] / "gallery" / it["file"]).is_file() for it in items)
    assert all(it["tokens"] for it in items)


def test_a_missing_optional_backend_is_reported_not_fatal(tmp_path, setup):
    from refineany3d.experiments.closed_set import make_backends

    built, skipped = make_backends(["always-ok", "models/missing.onnx"], ["models/missing.onnx"], 1)
    assert [s for s, _ in built] == ["always-ok"] and skipped[0]["spec"] == "models/missing.onnx"
    from refineany3d.errors import DataError

    with pytest.raises(DataError, match="missing.onnx"):  # a required backend's missing model is an error naming it
        make_backends(["models/missing.onnx"], [], 1)


def test_convergence_curve_and_self_termination(setup):
    from refineany3d.experiments.convergence import run_convergence

    r = run_convergence(setup["cfg"], setup["det"], setup["metrics"], setup["plots"], progress=False)
    ok, rnd = r["backends"]["always-ok"], r["backends"]["random"]
    assert [c["K"] for c in ok["curve"]] == [0, 1, 2, 3, 4]
    assert len({c["AP3D"] for c in ok["curve"]}) == 1  # never moves
    assert ok["self_termination"]["exit_1st_call_pct"] == 100
    st = rnd["self_termination"]
    assert 1.0 <= st["mean_calls"] <= 2.0 and st["exit_1st_call_pct"] + st["exit_2nd_call_pct"] + st[
        "cap_pct"
    ] == pytest.approx(100, abs=0.2)
    assert rnd["curve"][0]["AP3D"] == ok["curve"][0]["AP3D"]  # K = 0 is the input
    assert (setup["plots"] / "experiments" / "convergence.csv").read_text().startswith("K,backend,AP3D")


def test_oracle_depth_fixes_depth_only_errors(tiny, setup, tmp_path):
    from refineany3d.experiments.oracle import run_oracle

    det = tmp_path / "det"
    for f in sorted((tiny / "Omni3D").glob("*_test.json")):
        save_results(noisy_predictions(f, 2, depth_only=True), det / f.name)
    r = run_oracle(setup["cfg"], AutolabelConfig(image_root=str(tiny)), det, tmp_path)
    rows = r["rows"]
    assert rows["oracle_depth"]["AP3D"] == pytest.approx(100.0, abs=0.01)  # depth was the only error
    assert rows["oracle_all"]["AP3D"] == pytest.approx(100.0, abs=0.01)
    assert rows["baseline"]["AP3D"] < 100 and rows["oracle_dims"]["AP3D"] == pytest.approx(
        rows["baseline"]["AP3D"], abs=0.01
    )
    assert rows["autolabel_depth"]["AP3D"] is not None and r["matched"] == r["predictions"]


def test_autolabel_experiment_rows(tiny, setup, tmp_path):
    from refineany3d.autolabel.run import autolabel_files
    from refineany3d.experiments.autolabel import run_autolabel_experiment

    test_files = sorted((tiny / "Omni3D").glob("*_test.json"))
    train_files = sorted((tiny / "Omni3D").glob("*_train.json"))
    al = tmp_path / "autolabels"
    autolabel_files(
        AutolabelConfig(image_root=str(tiny)), test_files + train_files, train_files, tiny, al, progress=False
    )
    retrain = tmp_path / "retrain"
    for seed in (0, 1):
        for sub in ("detections_autolabel", "detections_refined"):
            shutil.copytree(setup["det"], retrain / f"seed{seed}" / sub)
    (retrain / "retrain.json").write_text(json.dumps({"seeds": [0, 1]}))
    refined = tmp_path / "refined"
    shutil.copytree(al, refined)  # what the refine stage writes for always-ok: the labels unmoved
    r = run_autolabel_experiment(setup["cfg"], setup["det"], retrain, al, refined, train_files, "always-ok", tmp_path)
    ap = {k: v["ap3d"]["overall"]["AP3D"] for k, v in r["detectors"].items()}
    assert ap["gt"] == ap["autolabel"] == ap["refined_autolabel"]  # the same predictions in all three folders
    assert sorted(r["seeds"]) == ["seed0", "seed1"]
    g = r["retrain_gain"]
    assert g["per_seed"] == {"seed0": 0.0, "seed1": 0.0} and not g["every_seed_positive"]  # equal folders: no gain
    q = r["label_quality_test"]
    assert q["autolabel"]["overall"] == q["refined_autolabel"]["overall"]  # always-ok refines nothing
    assert r["label_depth_error_train"]["autolabel"]["n"] > 0
    e = r["label_depth_error_test"]
    assert e["autolabel"]["n"] > 0 and e["autolabel"] == e["refined_autolabel"]


def test_coupled_samples_carry_detector_residuals_and_depth_targets(tiny, setup, tmp_path):
    from refineany3d.actions import SLOTS, target_action
    from refineany3d.curation.filter import filter_files, write_parquet
    from refineany3d.curation.perturb import run_perturb
    from refineany3d.experiments.coupled import build_coupled_samples

    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    loose = FilterConfig(
        min_footprint_px=8.0, max_truncation=1.0, min_visibility=0.0, min_iou_tight_proj=0.0, max_geom_truncation=1.0
    )
    write_parquet(filter_files(train, tiny, loose).kept, tmp_path / "ann.parquet")
    run_perturb(
        tmp_path / "ann.parquet",
        tmp_path / "crops",
        tmp_path / "samples.parquet",
        tmp_path / "rej.parquet",
        tmp_path / "p.json",
        None,
        PerturbConfig(shard_size=64),
        progress=False,
    )
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    r = build_coupled_samples(
        tmp_path / "samples.parquet", val, tiny, setup["det"], tmp_path / "c.parquet", CoupledConfig()
    )
    src, out = pq.read_table(tmp_path / "samples.parquet"), pq.read_table(tmp_path / "c.parquet")
    assert out.schema == src.schema and out.num_rows == src.num_rows == r["counts"]["samples"]
    assert r["counts"]["jittered"] > 0 and r["residuals"]
    o = out.to_pydict()
    for i in range(out.num_rows):
        tgt = target_action((o["depth"][i] - o["gt_depth"][i]) / o["s_obj"][i])
        assert tgt.tokens == o["target_tokens"][i] == SLOTS[o["slot"][i]].action.tokens
        assert o["r"][i] == pytest.approx((o["depth"][i] - o["gt_depth"][i]) / o["s_obj"][i])
    from refineany3d.config import DecisionAugmentConfig
    from refineany3d.decision.data import read_samples, render_row

    t = read_samples(tmp_path / "c.parquet", tmp_path / "crops")  # the decision model's own reader
    for i in range(min(len(t), 27)):
        assert t.gt_box(i).depth == pytest.approx(o["gt_depth"][i], rel=1e-6)
        assert render_row(t, i, DecisionAugmentConfig(), np.random.default_rng(i)).shape == (336, 336, 3)
    zero = build_coupled_samples(
        tmp_path / "samples.parquet", val, tiny, setup["det"], tmp_path / "z.parquet", CoupledConfig(strength=0.0)
    )
    z = pq.read_table(tmp_path / "z.parquet").to_pydict()
    s = src.to_pydict()
    np.testing.assert_allclose(z["center_cam"], s["center_cam"], atol=1e-9)
    np.testing.assert_allclose(z["dimensions"], s["dimensions"], atol=1e-12)
    assert zero["counts"]["target_changed"] == 0


def test_report_from_the_experiment_outputs_has_every_section(closed, setup, tmp_path):
    from refineany3d.report.build import SECTIONS, build_report

    html = build_report(setup["metrics"], setup["plots"], tmp_path / "index.html", "t").read_text()
    for sid in SECTIONS:
        assert f'id="{sid}"' in html
    assert html.count("data:image/png;base64,") >= 4 and "geometric-fit" in html


def test_the_gate_abstains_below_tau_and_is_calibrated_on_val(tiny, setup, tmp_path):
    """A real (random-init) CNN decision model behind the gate: tau 0 = its own decisions,
    tau 1.01 = never moves; calibration writes the sidecar the "gated:" backend reads."""
    import torch

    from refineany3d.decision.model import Arch, DecisionCNN, save_checkpoint
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, refine_all
    from refineany3d.experiments.gate import GatedDecider, calibrate_models, gate_path
    from refineany3d.refine.backends import make_decider

    torch.manual_seed(0)
    save_checkpoint(DecisionCNN(Arch(input_size=64, width=(8, 16, 16))), tmp_path / "m" / "decision.pt")
    inner = make_decider(str(tmp_path / "m"))
    test = TestSet.load(sorted((tiny / "Omni3D").glob("*_test.json")), tiny)
    preds = load_predictions(test, setup["det"])[:20]
    own = refine_all(test, preds, inner, 1)
    assert [r.tokens for r in refine_all(test, preds, GatedDecider(inner, 0.0), 1)] == [r.tokens for r in own]
    assert all(r.tokens == ["<depth_ok>"] for r in refine_all(test, preds, GatedDecider(inner, 1.01), 1))
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    out = calibrate_models(
        [str(tmp_path / "m")], val, tiny, setup["det"], GROUPS, 2, 16, tmp_path / "gate.json", grid=(0.0, 0.6, 1.01)
    )
    rec = out[str(tmp_path / "m")]
    assert rec["val_AP3D_best"] >= rec["val_AP3D_detector"] == rec["val_AP3D_by_tau"]["1.01"]  # never worse on val
    gated = make_decider(f"gated:{tmp_path / 'm'}")
    assert gated.tau == rec["tau"] and gate_path(tmp_path / "m").is_file() and "+gate" in gated.name


def test_the_per_dataset_gate_picks_a_tau_per_sub_dataset_and_never_moves_without_a_val_gain(tiny, setup, tmp_path):
    """calibrate_gate --by-dataset: each sub-dataset's tau is its best val AP3D (largest among ties),
    replaced by 1.01 where the val bootstrap lower bound is < 0; the gated backend reads it per query."""
    import torch

    from refineany3d.decision.model import Arch, DecisionCNN, save_checkpoint
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, refine_all
    from refineany3d.experiments.gate import NEVER_TAU, calibrate_models, pick_taus
    from refineany3d.refine.backends import make_decider

    scores = {"0.00": {"A": 10.0, "B": 5.0}, "0.60": {"A": 12.0, "B": 5.0}, "1.01": {"A": 11.0, "B": 5.0}}
    assert pick_taus(scores, (0.0, 0.6, 1.01)) == {"A": 0.6, "B": 1.01}  # B: a tie -> the fewer moves
    torch.manual_seed(0)
    model = DecisionCNN(Arch(input_size=64, width=(8, 16, 16)))
    with torch.no_grad():  # a model that moves: "closer" dominates, so the gate has something to stop
        model.direction.bias.copy_(torch.tensor([3.0, 0.0, 0.0]))
    save_checkpoint(model, tmp_path / "m" / "decision.pt")
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    out = calibrate_models(
        [str(tmp_path / "m")],
        val,
        tiny,
        setup["det"],
        GROUPS,
        2,
        16,
        None,
        grid=(0.0, 1.01),
        by_dataset=True,
        n_boot=20,
    )
    rec = out[str(tmp_path / "m")]
    names = {TestSet.load(val, tiny).name_of(k) for k in range(len(val))}
    assert set(rec["tau_by_dataset"]) == names == set(rec["val_delta_ci"]) and rec["tau"] == NEVER_TAU
    for n, tau in rec["tau_by_dataset"].items():
        lo = (rec["val_delta_ci"][n] or {}).get("lo")
        assert tau == (NEVER_TAU if lo is None or lo < 0 else rec["best_tau_by_dataset"][n])
        assert (n in rec["never_move"]) == (tau == NEVER_TAU and rec["best_tau_by_dataset"][n] != NEVER_TAU)
    gated = make_decider(f"gated:{tmp_path / 'm'}")
    assert gated.by_dataset == rec["tau_by_dataset"] and gated.name.endswith("+gate-per-dataset")
    # per query: a sub-dataset at tau 1.01 never moves, one at tau 0 keeps the model's own decisions
    gated.by_dataset = {"SynthStreet": 0.0, "SynthRoom": NEVER_TAU}
    test = TestSet.load(sorted((tiny / "Omni3D").glob("*_test.json")), tiny)
    preds = load_predictions(test, setup["det"])
    own = refine_all(test, preds, gated.inner, 1)
    names = [test.name_of(test.owner[int(p["image_id"])]) for p in preds]
    for name, r, o in zip(names, refine_all(test, preds, gated, 1), own):
        assert r.tokens == (o.tokens if name == "SynthStreet" else ["<depth_ok>"])
    moves = {n for n, o in zip(names, own) if o.tokens != ["<depth_ok>"]}
    assert moves == {"SynthStreet", "SynthRoom"}  # the model itself moves boxes of both


def test_factor_boxes_interpolate_between_the_gt_box_and_the_detector_box():
    from refineany3d.experiments.closed_set import factor_box
    from refineany3d.geometry.box import Box3D

    R = np.eye(3)
    gt = {"center_cam": [1.0, 0.5, 10.0], "dimensions": [2.0, 1.5, 4.0], "R_cam": R.tolist()}
    c, s = np.cos(0.3), np.sin(0.3)
    pose = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    pred = {"center_cam": [1.4, 0.6, 12.0], "dimensions": [2.2, 1.4, 4.5], "pose": pose}
    none = factor_box(pred, gt, False, False, False)
    assert none.depth == pytest.approx(12.0) and np.allclose(none.center / 12.0, np.array(gt["center_cam"]) / 10.0)
    assert np.allclose(none.dims, gt["dimensions"]) and np.allclose(none.R, R)
    full = factor_box(pred, gt, True, True, True)
    ref = Box3D(pred["center_cam"], pred["dimensions"], np.array(pose))
    assert np.allclose(full.corners(), ref.corners())
    assert np.allclose(factor_box(pred, gt, True, False, False).dims, pred["dimensions"])


def test_paired_bootstrap_is_zero_for_no_change_and_matches_the_evaluator(tiny, setup):
    from refineany3d.eval.bootstrap import paired_bootstrap
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, ap3d

    test = TestSet.load(sorted((tiny / "Omni3D").glob("*_test.json")), tiny)
    preds = load_predictions(test, setup["det"])
    same = paired_bootstrap(test.datasets, preds, preds, 20, 0)
    assert same["overall"] == {"delta": 0.0, "lo": 0.0, "hi": 0.0, "p_le_0": 1.0}
    worse = [
        dict(
            p,
            center_cam=[c * 1.3 for c in p["center_cam"]],
            bbox3D=[[c * 1.3 for c in v] for v in p["bbox3D"]],
            depth=p["depth"] * 1.3,
        )
        for p in preds
    ]
    ci = paired_bootstrap(test.datasets, preds, worse, 50, 0)
    expected = ap3d(test, worse)["overall"]["AP3D"] - ap3d(test, preds)["overall"]["AP3D"]
    assert ci["overall"]["delta"] == pytest.approx(expected, abs=0.02)
    assert ci["overall"]["lo"] <= ci["overall"]["delta"] <= ci["overall"]["hi"] and ci["overall"]["delta"] < 0


@pytest.fixture(scope="module")
def fusion(tiny, setup) -> dict:
    from refineany3d.experiments.scene_fusion import calibrate_fusion
    from refineany3d.io.atomic import atomic_write_json

    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    model, record = calibrate_fusion(
        val,
        train,
        tiny,
        setup["det"],
        GROUPS,
        {"KITTI": {"height": 1.65, "height_sd": 0.1}},
        [0.5, 1.0],
        [0.0, 0.02],
        20,
        0,
    )
    path = setup["work"] / "fusion.json"
    atomic_write_json(path, model.to_json())
    return {"model": model, "record": record, "path": path}


def test_fusion_is_calibrated_on_val_with_priors_from_train(fusion):
    rec, model = fusion["record"], fusion["model"]
    assert rec["selection"]["configurations_tried"] == 4
    assert set(rec["selection"]["chosen"]) <= {"SynthStreet", "SynthRoom"} and "KITTI" in model.datasets
    assert model.datasets["KITTI"].margin == float("inf")  # a prior-only dataset never moves (the grid leaves it alone)
    street = rec["priors"]["SynthStreet"]
    assert 1.2 < street["height"] < 2.0  # the synthetic street camera stands 1.45-1.8 m high
    for _name, c in rec["selection"]["chosen"].items():  # never worse than the detector on val
        assert c.get("never_move") or c["val_AP3D"] >= c["val_AP3D_detector"]
        assert c["val_delta_ci"]["lo"] <= c["val_delta_ci"]["hi"]


def test_the_fusion_backend_moves_only_depth_and_never_reads_gt(tiny, setup, fusion):
    """Scores, dims and yaw never change; the refiner receives no GT-only field (same result with
    and without gt_depth); the second call answers ok."""
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, refine_all, refined_predictions
    from refineany3d.refine.backends import make_decider
    from refineany3d.refine.loop import RefineObject

    dec = make_decider(f"fusion:{fusion['path']}")
    for _name, cal in fusion["model"].datasets.items():  # force moves, to exercise them
        cal.margin = 0.0
    dec.model = fusion["model"]
    test = TestSet.load(sorted((tiny / "Omni3D").glob("*_test.json")), tiny)
    preds = load_predictions(test, setup["det"])
    seen = []
    orig = dec.prepare_image

    def spy(objects):
        seen.extend(objects)
        assert all(isinstance(o, RefineObject) and o.gt_depth is None for o in objects)
        orig(objects)

    dec.prepare_image = spy
    res = refine_all(test, preds, dec, 2)
    assert len(seen) == len(preds) and any(r.box.depth != r.depths[0] for r in res)
    for p, r, q in zip(preds, res, refined_predictions(preds, res, dec.name)):
        assert q["score"] == p["score"] and q["dimensions"] == p["dimensions"] and np.allclose(q["pose"], p["pose"])
        if r.box.depth != r.depths[0]:
            assert r.tokens[-1] == "<depth_ok>" and r.tokens[0] != "<depth_ok>"
        else:
            assert r.tokens == ["<depth_ok>"]


def test_ceilings_bound_the_refiners(tiny, setup, fusion):
    from refineany3d.experiments.ceilings import run_ceilings

    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    test = sorted((tiny / "Omni3D").glob("*_test.json"))
    r = run_ceilings(val, test, tiny, setup["det"], GROUPS, fusion["path"])
    rows = r["test"]["rows"]
    assert rows["a_gt_depth_on_ray"]["AP3D"] >= rows["detector"]["AP3D"]
    assert rows["a_gt_depth_on_ray"]["AP3D"] >= rows["d_scene_fusion"]["AP3D"] - 1e-6
    assert set(rows) >= {"b_perfect_visual_judge", "c_shrunk_visual_judge", "d_scene_fusion_oracle_plane"}
    e = r["test"]["errors"]["SynthStreet"]
    assert e["yaw_err_median_mod90_deg"] <= e["yaw_err_median_mod180_deg"] <= e["yaw_err_median_deg"]
    assert e["yaw_err_median_mod90_deg"] <= e["yaw_err_median_box_deg"]  # each box: the min of two readings or one
    assert e["yaw_over_30deg_symmetric_pct"] + e["yaw_over_30deg_real_pct"] <= 100
    assert -1 <= e["corr_depth_err_size_err"] <= 1
    info = r["input_information"]
    assert info["fit_on"] == "val" and info["scored_on"] == "test"
    rows = [row for row in info.values() if isinstance(row, dict)]
    assert rows and all(row["n_test"] >= 10 for row in rows)
    assert all(row[k]["r2_test"] <= 1 for row in rows for k in ("category", "scene", "scene+all"))


def error_tables(seed, n=400, slope=0.0):
    """Val and test error tables (error_inputs.error_table's layout) where y = slope x the dims' log
    ratio to the category prior + noise, and the scene move carries half of y."""
    rng = np.random.default_rng(seed)

    def one():
        cats = rng.choice(["car", "van"], n)
        prior = np.where(cats[:, None] == "car", np.log([1.8, 1.5, 4.2]), np.log([2.0, 2.0, 5.0]))
        gt = prior + rng.normal(0, 0.05, (n, 3))
        dims = gt + rng.normal(0, 0.08, (n, 3))
        y = slope * (dims - prior).mean(axis=1) + rng.normal(0, 0.05, n)
        scene = 0.5 * y + rng.normal(0, 0.02, n)
        box2d = rng.normal(0, 0.1, (n, 3))  # unrelated to y
        return {"y": y, "category": cats, "log_dims": dims, "gt_log_dims": gt, "box2d": box2d, "scene": scene}

    return {"SynthStreet": one()}, {"SynthStreet": one()}


def test_input_information_finds_an_input_that_carries_the_error_and_none_that_does_not():
    from refineany3d.experiments.error_inputs import input_information

    row = input_information(*error_tables(0, slope=2.0))["SynthStreet"]
    assert row["dims_prior"]["r2_test"] > 0.5 and row["category"]["r2_test"] < 0.05
    assert row["scene"]["r2_test"] > 0.8 and row["median_abs_test_none"] > row["dims_prior"]["median_abs_test"]
    null = input_information(*error_tables(1, slope=0.0))["SynthStreet"]
    assert null["dims_prior"]["r2_test"] < 0.05 and null["category+dims"]["r2_test"] < 0.05
    assert null["box2d"]["r2_test"] < 0.05


def test_crossfit_gives_every_train_image_a_box_from_a_detector_that_never_saw_it(tiny, tmp_path):
    from refineany3d.config import DetectorConfig
    from refineany3d.detector.crossfit import crossfit_predictions, fold_of_images

    folds = fold_of_images(range(10), 4, 0)
    assert sorted(np.bincount(list(folds.values()))) == [2, 2, 3, 3]  # balanced
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    cfg = DetectorConfig(
        train=[str(f) for f in train],
        val=[],
        predict=[str(f) for f in train],
        image_root=str(tiny),
        epochs=1,
        max_train_objects=64,
        batch_size=32,
    )
    r = crossfit_predictions(cfg, train, tiny, 2, 0, tmp_path / "cf", progress=False)
    for f in train:
        ds = load_omni3d(f)
        preds = json.loads((tmp_path / "cf" / f.name).read_text())
        assert {p["image_id"] for p in preds} <= {im["id"] for im in ds.images}
        assert len(preds) == r["predictions"][f.name] > 0
        for k in range(2):  # the fold-k detector was trained without the fold-k images
            held = {
                im["id"] for im in json.loads((tmp_path / "cf/folds" / str(k) / "held" / f.name).read_text())["images"]
            }
            trained = {
                im["id"] for im in json.loads((tmp_path / "cf/folds" / str(k) / "train" / f.name).read_text())["images"]
            }
            assert held and not held & trained and held | trained == {im["id"] for im in ds.images}


def test_the_scene_regressor_trains_on_train_boxes_and_is_selected_on_val(tiny, setup, fusion, tmp_path):
    from refineany3d.experiments.scene_regressor import train_regressor

    cf = tmp_path / "cf"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    for f in train:  # stand-in for the cross-fitted boxes: the same noise model as the val / test ones
        save_results(noisy_predictions(f, 5), cf / f.name)
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    model, rec = train_regressor(
        train, val, tiny, cf, setup["det"], fusion["path"], GROUPS, [1.0, 100.0], [1.0], [0.0, 0.02], 20, 0
    )
    assert rec["selection"]["configurations_tried"] == 2 * len(model.datasets) + 2
    for _name, st in rec["datasets"].items():
        assert "skipped" in st or (st["train_objects"] >= 50 and len(st["weights"]) == 14)
    dec, preds, res = refine_test_split("regressor", model, tmp_path / "reg.json", tiny, setup["det"])
    assert all(r.n_calls <= 2 for r in res) and dec.name == "scene-regressor"


def refine_test_split(spec_kind: str, model, path: Path, tiny: Path, det: Path):
    """Save a scene model, load it as the `spec_kind:` backend and refine the tiny test split's
    detections with it (T_max 2): (decider, predictions, results)."""
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, refine_all
    from refineany3d.io.atomic import atomic_write_json
    from refineany3d.refine.backends import make_decider

    atomic_write_json(path, model.to_json())
    dec = make_decider(f"{spec_kind}:{path}")
    test = TestSet.load(sorted((tiny / "Omni3D").glob("*_test.json")), tiny)
    preds = load_predictions(test, det)
    return dec, preds, refine_all(test, preds, dec, 2)


def test_the_gain_head_trains_per_seed_keeps_the_step_contract_and_moves_only_depth(tiny, setup, fusion, tmp_path):
    """One model per seed, margins chosen on val; as a backend it answers the paper's tokens, each
    move is exactly its token's step, at most T_max calls, and scores / dims / yaw never change."""
    from refineany3d.actions import ALL_ACTIONS
    from refineany3d.config import GainHeadConfig
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, refined_predictions
    from refineany3d.experiments.gain_head import gain_table, train_gain_heads
    from refineany3d.io.omni3d import prediction_box
    from refineany3d.refine.fusion import FusionModel

    cf = tmp_path / "cf"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    for f in train:  # stand-in for the cross-fitted boxes: the same noise model as the val / test ones
        save_results(noisy_predictions(f, 5), cf / f.name)
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    cfg = GainHeadConfig(
        hidden=[16], epochs=3, margins=[0.0, 0.01], seeds=[0, 1], min_train_objects=20, min_val_objects=3
    )
    models, rec = train_gain_heads(
        train, val, tiny, cf, setup["det"], fusion["path"], cfg, GROUPS, 2, 16, 20, progress=False
    )
    assert set(models) == {"seed0", "seed1"} and set(rec["seeds"]) == {0, 1} and "plans_seeds" not in rec
    assert rec["configurations_tried"] == 2 * 2
    for split in ("train", "val"):  # every prediction is used or counted under one reason
        acc = rec[f"{split}_accounting"]
        assert acc["predictions"] == sum(v for k, v in acc.items() if k != "predictions") and acc["used"] > 0
    assert rec["train_accounting"]["predictions"] == rec["train_predictions"]
    train_ts = TestSet.load(train, tiny)
    tables = gain_table(train_ts, load_predictions(train_ts, cf), FusionModel.load(fusion["path"]), with_moves=True)
    assert sum(len(x) for x, *_ in tables.values()) == 7 * rec["train_accounting"]["used"]  # the box + 6 moves
    for s in rec["seeds"].values():
        for _name, q in s["val_head_quality"].items():
            assert "skipped" in q or (q["train_states"] % 7 == 0 and 0 <= q["best_action_agreement_pct"] <= 100)
    model = models["seed0"]
    assert model.datasets, rec["seeds"][0]["val_head_quality"]
    for head in model.datasets.values():  # force moves, to exercise them
        head.margin = -1.0
    dec, preds, res = refine_test_split("gainhead", model, tmp_path / "gain.json", tiny, setup["det"])
    assert dec.name == "gain-head" and dec.needs_image is False
    tokens = {a.tokens: a for a in ALL_ACTIONS}
    assert any(r.box.depth != r.depths[0] for r in res)
    for p, r, q in zip(preds, res, refined_predictions(preds, res, dec.name)):
        assert r.n_calls <= 2 and q["score"] == p["score"] and q["dimensions"] == p["dimensions"]
        assert np.allclose(q["pose"], p["pose"])
        s_obj = prediction_box(p).s_obj
        for t, d0, d1 in zip(r.tokens, r.depths, r.depths[1:]):
            assert d1 == pytest.approx(max(d0 + tokens[t].depth_delta(s_obj), 0.1))


def test_a_gain_head_with_scene_plans_trains_beside_the_steps_only_one(tiny, setup, fusion, tmp_path):
    """With gain_head.plans the stage trains both heads on one table: the steps-only head is the one
    trained without plans (same weights), and the plan head's every move is a fixed step or a move
    to a plan's depth whose token describes it; scores / dims / yaw never change."""
    from refineany3d.config import GainHeadConfig
    from refineany3d.experiments.gain_head import train_gain_heads

    cf = tmp_path / "cf"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    for f in train:
        save_results(noisy_predictions(f, 5), cf / f.name)
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    kw = dict(hidden=[16], epochs=3, margins=[0.0, 0.01], seeds=[0], min_train_objects=20, min_val_objects=3)
    run = (train, val, tiny, cf, setup["det"], fusion["path"])
    rest = (GROUPS, 2, 16, 20)
    plain, _ = train_gain_heads(*run, GainHeadConfig(**kw), *rest, progress=False)
    models, rec = train_gain_heads(*run, GainHeadConfig(**kw, plans=["fused", "row"]), *rest, progress=False)
    assert set(models) == {"seed0", "plans_seed0"} and rec["plans"] == ["fused", "row"]
    assert models["seed0"].to_json()["datasets"] == plain["seed0"].to_json()["datasets"]
    assert rec["configurations_tried"] == 2 * 2 and set(rec["plans_seeds"]) == {0}
    model = models["plans_seed0"]
    assert model.plans == ("fused", "row") and model.datasets
    for name, head in model.datasets.items():
        assert head.mlp.layers[-1][1].shape == (8,), name  # 6 moves + 2 plans
        head.margin = -1.0  # force moves, to exercise them
    dec, preds, res = refine_test_split("gainhead", model, tmp_path / "plans.json", tiny, setup["det"])
    assert dec.name == "gain-head-plans"  # a row of its own wherever a backend has one
    assert {"step", "plan"} <= set(move_kinds(dec, preds, res))  # both kinds of move were made


def move_kinds(dec, preds, res) -> list[str]:
    """'step' or 'plan' per move of a plan head's refinement, after checking that each move is a
    fixed step or a move whose token describes it, at most T_max calls, scores / dims / yaw unchanged."""
    from refineany3d.actions import ALL_ACTIONS, target_action
    from refineany3d.experiments.common import refined_predictions
    from refineany3d.io.omni3d import prediction_box

    tokens = {a.tokens: a for a in ALL_ACTIONS}
    kinds = []
    for p, r, q in zip(preds, res, refined_predictions(preds, res, dec.name)):
        assert r.n_calls <= 2 and q["score"] == p["score"] and q["dimensions"] == p["dimensions"]
        assert np.allclose(q["pose"], p["pose"])
        s_obj = prediction_box(p).s_obj
        for t, d0, d1 in zip(r.tokens, r.depths, r.depths[1:]):
            step = d1 == pytest.approx(max(d0 + tokens[t].depth_delta(s_obj), 0.1))
            assert step or target_action((d0 - d1) / s_obj) == tokens[t]
            kinds.append("step" if step else "plan")
    return kinds


def test_display_names_tell_two_trainings_seeds_apart():
    from types import SimpleNamespace

    from refineany3d.experiments.closed_set import display_name

    d = SimpleNamespace(name="gain-head")
    a = display_name("gainhead:models/gain_head/seed0.json", d)
    b = display_name("gainhead:models/gain_head_cf1/seed0.json", d)
    assert a == "gain-head (gain_head/seed0.json)" and b == "gain-head (gain_head_cf1/seed0.json)"
    cnn = SimpleNamespace(name="decision-cnn-onnx")
    assert display_name("models/decision_coupled.onnx", cnn) == "decision-cnn-onnx (decision_coupled.onnx)"
    assert display_name("geometric", SimpleNamespace(name="geometric-fit")) == "geometric-fit"


def test_detector_box_samples_label_the_best_iou_action_and_account_for_every_prediction(tiny, setup, tmp_path):
    """Cross-fitted boxes -> one crop per object (cut around its own 2D box, as at inference) and 7
    states each, labelled with the move of largest IoU gain (ok unless it clears the margin); every
    prediction is kept or rejected with a reason; the table reads as decision-model samples."""
    from refineany3d.actions import ALL_ACTIONS
    from refineany3d.config import DetboxConfig
    from refineany3d.experiments.common import TestSet
    from refineany3d.experiments.detbox import build_detbox_samples, read_detbox
    from refineany3d.refine.gainhead import action_gains, moved
    from refineany3d.refine.predictions import prediction_box2d
    from refineany3d.render import CropSpec

    cf = tmp_path / "cf"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    n_in = 0
    for k, f in enumerate(train):
        preds = noisy_predictions(f, 5)
        far = dict(preds[0], ann_id=-1, center_cam=[50.0, 0.0, 60.0])  # matches no GT
        preds.append(far)
        if k == 0:
            preds[2]["category_name"] = "novelthing"  # not an evaluated class: never a training state
        save_results(preds, cf / f.name)
        n_in += len(preds)
    spec, cfg = CropSpec(96, 1.5), DetboxConfig(label_margin=0.01)
    s = build_detbox_samples(train, tiny, cf, spec, cfg, tmp_path / "out", progress=False)
    assert s["predictions"] == n_in == s["objects"] + s["rejected"] and s["rows"] == 7 * s["objects"] > 0
    assert s["reject_reasons"]["no evaluated-class GT match (3D IoU >= 0.5 or its ann_id)"] >= len(train) + 1
    rej = pq.read_table(tmp_path / "out/rejects.parquet").to_pylist()
    assert len(rej) == s["rejected"] and all(r["stage"] == "detbox_samples" and r["reason"] for r in rej)
    t = read_detbox(tmp_path / "out")
    assert len(t) == s["rows"] and set(t.slot) == {-1} and set(t.split) == {"train"}
    rows = pq.read_table(tmp_path / "out/samples.parquet").to_pylist()
    test = TestSet.load(train, tiny)
    tokens = {a.tokens: a for a in ALL_ACTIONS}
    for i in range(0, len(t), 11):
        row, box = rows[i], t.box(i)
        gt = annotation_box(test.anns[int(t.ann_id[i])])
        gains = action_gains([box], [gt])[0]
        label = tokens[row["target_tokens"]]
        assert row["best_gain"] == pytest.approx(gains[label.index])
        if label.index == 6:
            assert gains[:6].max() <= cfg.label_margin
        else:
            assert gains[label.index] == pytest.approx(gains[:6].max()) and gains[label.index] > cfg.label_margin
            assert moved(box, label).depth != box.depth
        assert t.crop_file(i).is_file() and int(t.crop[i, 3]) == 96
    first = next(i for i in range(len(t)) if rows[i]["start"] == "detector")
    pred = next(p for f in train for p in json.loads((cf / f.name).read_text()) if p.get("ann_id") == t.ann_id[first])
    want = spec.around(prediction_box2d(pred, t.box(first), test.camera(int(rows[first]["image_id"]))))
    assert np.allclose(t.crop[first], [want.x0, want.y0, want.scale, want.size])

    # train_detbox end to end at toy size (the detector-box table standing in for the slot samples too)
    from dataclasses import replace

    from refineany3d.config import DecisionConfig, Params
    from refineany3d.experiments.detbox import train_detbox
    from refineany3d.refine.backends import OnnxDecider

    params = Params()
    params.decision = DecisionConfig(
        input_size=64, epochs=1, batch_size=32, workers=0, calibrate=False, splits=["train"], val_fraction=0.3
    )
    params.export = replace(params.export, parity_samples=4, eval_samples=8, int8=False)
    params.perturb = replace(params.perturb, crop_size=96)
    out = tmp_path / "out"
    rec = train_detbox(
        params,
        out / "samples.parquet",
        out / "crops",
        out,
        tmp_path / "m",
        tmp_path / "m.onnx",
        tmp_path / "detbox.json",
        progress=False,
    )
    assert rec["detbox_rows"] == len(t) and rec["train"]["extra"]["share"] == 0.5
    assert rec["train"]["extra"]["train_rows"] > 0 and rec["export"]["parity"]["passed"]
    dec = OnnxDecider(tmp_path / "m.onnx")
    assert dec.name == "decision-cnn-onnx-camaware" and dec.crop == CropSpec(96, 1.5)

    # evaluate_detbox: the closed-set row and Refine3D of that model alone, on the tiny test files
    from refineany3d.config import Refine3DConfig
    from refineany3d.experiments.detbox_eval import evaluate_detbox

    params.experiments = replace(setup["cfg"], gallery=2)
    std = [{"dataset": str(tiny / "Omni3D/SynthStreet_test.json"), "image_root": str(tiny)}]
    params.refine3d = replace(Refine3DConfig(), splits={"standard": std}, max_objects=6)
    params.filter = FilterConfig(
        min_footprint_px=8.0, max_truncation=1.0, min_visibility=0.0, min_iou_tight_proj=0.0, max_geom_truncation=1.0
    )
    onnx = str(tmp_path / "m.onnx")
    (tmp_path / "m.onnx.gate.json").write_text(json.dumps({"tau": 1.01, "tau_by_dataset": {"SynthStreet": 0.0}}))
    ev = evaluate_detbox(params, onnx, setup["det"], tmp_path / "ev", progress=False)
    g = ev["closed_set_gated"]  # the gated row: SynthRoom never moves, SynthStreet as the model decides
    assert "+gate-per-dataset" in g["backend"] and g["delta"]["per_dataset"]["SynthRoom"] == 0.0
    assert g["delta"]["per_dataset"]["SynthStreet"] == ev["closed_set"]["delta"]["per_dataset"]["SynthStreet"]
    cs = ev["closed_set"]
    assert cs["backend"] and set(cs["delta"]["per_dataset"]) == {"SynthStreet", "SynthRoom"}
    assert cs["delta_ci"]["overall"]["lo"] <= cs["delta"]["AP3D"] <= cs["delta_ci"]["overall"]["hi"]
    assert ev["refine3d"]["backend"] == dec.name and 0 < ev["refine3d"]["splits"]["standard"]["n"] <= 6 * 9

    # detbox_seeds: a further seed trained with the same recipe, scored once; seed 0 read, not re-scored
    from refineany3d.experiments.detbox_seeds import run_detbox_seeds, seed_summary

    (tmp_path / "ev.json").write_text(json.dumps(ev))
    params.detbox = replace(params.detbox, extra_seeds=[3])
    sd = run_detbox_seeds(
        params,
        out / "samples.parquet",
        out / "crops",
        out,
        setup["det"],
        tmp_path / "ev.json",
        tmp_path / "detbox.json",
        tmp_path / "seeds",
        tmp_path / "seeds_out",
        progress=False,
    )
    assert set(sd["closed_set"]) == {"0", "3"} == set(sd["val"]) and (tmp_path / "seeds/seed3.onnx").is_file()
    assert sd["closed_set"]["0"]["delta"] == cs["delta"] and sd["trained"][0]["parity"]
    assert sd["summary"]["seeds"] == [0, 3] and sd["summary"]["min"] <= sd["summary"]["mean"] <= sd["summary"]["max"]
    rows = {
        0: {"delta": {"AP3D": 1.0, "per_dataset": {"A": 1.0, "B": 0.0}}},
        1: {"delta": {"AP3D": 2.0, "per_dataset": {"A": 0.5, "B": 0.0}}},
    }
    summ = seed_summary(rows)
    assert summ["gain_on_every_seed"] and summ["per_dataset"]["B"] == {"up": 0, "zero": 2, "down": 0}
    rows[1]["delta"]["per_dataset"]["B"] = -0.1
    assert not seed_summary(rows)["gain_on_every_seed"] and seed_summary(rows)["mean"] == 1.5


def test_fixed_states_are_never_redrawn_by_the_augmentation(tiny, tmp_path):
    """A slot -1 row (a detector's box) keeps its box and target under resample_r; slot rows still redraw."""
    from refineany3d.config import DecisionAugmentConfig
    from refineany3d.decision.data import SampleTable, redraw_box

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    box = Box3D([0.5, 0.2, 8.0], [1.0, 1.0, 2.0], np.eye(3))
    n = 2
    t = SampleTable(
        np.array(["a", "b"], dtype=object),
        np.array([1, 2]),
        np.array([-1, 0]),
        np.array([0.3, 0.3]),
        np.array([-1, -1]),
        np.array([0, 0]),
        np.array(["x.jpg"] * n, dtype=object),
        np.array([[200.0, 100.0, 1.0, 336]] * n),
        np.stack([K.ravel()] * n),
        np.stack([box.center] * n),
        np.stack([box.dims] * n),
        np.stack([np.eye(3).ravel()] * n),
        np.array(["train"] * n, dtype=object),
        tmp_path,
    )
    assert DecisionAugmentConfig().resample_r
    rng = np.random.default_rng(0)
    assert np.allclose(redraw_box(t, 0, rng).center, box.center)
    assert not np.allclose(redraw_box(t, 1, rng).center, box.center)


def test_the_scene_cnn_reads_the_fusion_opinions_as_at_inference(tiny, setup, fusion, tmp_path):
    """scene_samples adds each detector-box state's scene vector (its image's leave-one-out ground fit
    under the val calibration), exactly what the backend's prepare_image computes at inference; the
    trained model carries the calibration, reads the scene features, and moves only depth."""
    from dataclasses import replace

    from refineany3d.config import DecisionConfig, DetboxConfig, Params
    from refineany3d.decision.scene import SCENE_FEATURES, relative_scene
    from refineany3d.experiments.closed_set import load_predictions
    from refineany3d.experiments.common import TestSet, refine_all, refined_predictions
    from refineany3d.experiments.detbox import build_detbox_samples
    from refineany3d.experiments.scenecnn import build_scene_samples, train_scenecnn
    from refineany3d.imagefile import read_rgb
    from refineany3d.refine.backends import OnnxDecider
    from refineany3d.refine.predictions import objects_of_image
    from refineany3d.render import CropSpec

    cf, out = tmp_path / "cf", tmp_path / "detbox"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    for f in train:
        save_results(noisy_predictions(f, 7), cf / f.name)
    spec = CropSpec(96, 1.5)
    s = build_detbox_samples(train, tiny, cf, spec, DetboxConfig(), out, progress=False)
    sc = build_scene_samples(train, tiny, cf, out, fusion["path"], tmp_path / "scene", progress=False)
    assert sc["rows"] == s["rows"] > 0 and 0 < sc["scene_available"] <= 1 and sc["row_available"] > 0
    rows = pq.read_table(tmp_path / "scene/samples.parquet").to_pylist()
    assert all(len(r["scene"]) == len(SCENE_FEATURES) for r in rows)

    # the stored vector of a detector state = the backend's own, computed from that image's predictions
    dec_rows = [r for r in rows if r["start"] == "detector" and r["scene"][0] == 1.0]
    row = dec_rows[0]
    test = TestSet.load(train, tiny)
    preds = load_predictions(test, cf)
    i = int(row["sample_id"][3:].split("_")[0])
    image_id = int(preds[i]["image_id"])
    group = [(j, p) for j, p in enumerate(preds) if int(p["image_id"]) == image_id]
    image = test.images[image_id]
    objs = objects_of_image(
        image, read_rgb(tiny / image["file_path"]), test.camera(image_id), group, [""] * len(preds), "<t>",
        test.name_of(test.owner[image_id]), spec,
    )  # fmt: skip

    params = Params()
    params.decision = DecisionConfig(
        input_size=64, epochs=1, batch_size=32, workers=0, calibrate=False, splits=["train"], val_fraction=0.3
    )
    params.export = replace(params.export, parity_samples=4, eval_samples=8, int8=False)
    params.perturb = replace(params.perturb, crop_size=96)
    rec = train_scenecnn(
        params,
        out / "samples.parquet",
        out / "crops",
        tmp_path / "scene",
        out / "crops",
        fusion["path"],
        tmp_path / "m",
        tmp_path / "m.onnx",
        tmp_path / "scenecnn.json",
        progress=False,
    )
    assert rec["scene_rows"] == s["rows"] and rec["export"]["parity"]["passed"]
    dec = OnnxDecider(tmp_path / "m.onnx")
    assert dec.name == "decision-cnn-onnx-camaware-scene" and dec.fusion is not None
    dec.prepare_image(objs)
    k = [j for j, _ in group].index(i)
    assert np.allclose(objs[k].scene.raw, row["scene"])
    assert np.allclose(
        relative_scene(objs[k].scene.raw, row["depth"]), relative_scene(np.array(row["scene"]), row["depth"])
    )

    # it reads the scene: the same queries without their scene give other logits
    from refineany3d.refine.loop import make_query
    from refineany3d.render import crop_image

    rgb = read_rgb(tiny / image["file_path"])
    for o in objs:
        o.crop = crop_image(rgb, o.transform)
    qs = [make_query(o, o.box) for o in objs]
    ctx = dec.contexts(qs)
    assert ctx.shape == (len(qs), 6 + len(SCENE_FEATURES)) and np.abs(ctx[:, 6:]).sum() > 0
    from refineany3d.decision.codec import preprocess

    x = preprocess([q.image for q in qs], dec.input_size)
    blank = ctx.copy()
    blank[:, 6:] = 0.0
    assert not np.allclose(dec.logits(x, ctx)[0], dec.logits(x, blank)[0])

    # in the closed-set loop: only depth moves, score / dims / pose untouched, at most 2 calls
    tests = sorted((tiny / "Omni3D").glob("*_test.json"))
    tset = TestSet.load(tests, tiny)
    tp = load_predictions(tset, setup["det"])
    res = refine_all(tset, tp, dec, 2)
    for p, r, q in zip(tp, res, refined_predictions(tp, res, dec.name)):
        assert r.n_calls <= 2 and q["score"] == p["score"] and q["dimensions"] == p["dimensions"]
        assert np.allclose(q["pose"], p["pose"])


def test_a_scene_seed_trains_the_scene_recipe(tiny, setup, fusion, tmp_path):
    """detbox_seeds with scene inputs (stage scenecnn_seeds): each seed's checkpoint reads the scene
    features and carries the fusion calibration, and its ONNX file is the scene-aware backend."""
    from dataclasses import replace

    from refineany3d.config import DecisionConfig, DetboxConfig, Params
    from refineany3d.decision.data import read_samples
    from refineany3d.decision.model import load_model
    from refineany3d.decision.scene import SCENE_FEATURES
    from refineany3d.experiments.detbox import build_detbox_samples
    from refineany3d.experiments.detbox_seeds import export_seed, train_seed
    from refineany3d.experiments.scenecnn import build_scene_samples
    from refineany3d.refine.backends import OnnxDecider
    from refineany3d.refine.fusion import FusionModel
    from refineany3d.render import CropSpec

    cf, out = tmp_path / "cf", tmp_path / "detbox"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    for f in train:
        save_results(noisy_predictions(f, 8), cf / f.name)
    build_detbox_samples(train, tiny, cf, CropSpec(96, 1.5), DetboxConfig(), out, progress=False)
    build_scene_samples(train, tiny, cf, out, fusion["path"], tmp_path / "scene", progress=False)
    params = Params()
    params.decision = DecisionConfig(
        input_size=64, epochs=1, batch_size=32, workers=0, calibrate=False, splits=["train"], val_fraction=0.3
    )
    params.export = replace(params.export, parity_samples=4, eval_samples=8, int8=False)
    params.perturb = replace(params.perturb, crop_size=96)
    extra = read_samples(tmp_path / "scene/samples.parquet", out / "crops")
    cal = FusionModel.load(fusion["path"]).to_json()
    t = train_seed(params, out / "samples.parquet", out / "crops", extra, 5, tmp_path / "seeds", False, cal)
    t = export_seed(params, out / "samples.parquet", out / "crops", t)
    _, ckpt = load_model(tmp_path / "seeds/seed5")
    assert ckpt["context"][-len(SCENE_FEATURES) :] == list(SCENE_FEATURES) and ckpt["scene_calibration"] == cal
    assert t["parity"] and OnnxDecider(t["onnx"]).name.endswith("-camaware-scene")

    # scenecnn_seed_gates: the seed behind a val gate of its own (kept in the stage's folder), scored once
    from refineany3d.config import DetectorConfig
    from refineany3d.errors import DataError
    from refineany3d.experiments.detbox_seeds import gate_seeds

    params.experiments = replace(setup["cfg"], gallery=0)
    params.detector = replace(DetectorConfig(), val=[str(tiny / "Omni3D/*_val.json")], image_root=str(tiny))
    params.scene = replace(params.scene, n_boot=20)
    seed0_row = {
        "backend": "x+gate-per-dataset",
        "delta": {"AP3D": 0.5, "per_dataset": {"SynthRoom": 0.0, "SynthStreet": 1.0}},
    }
    (tmp_path / "seeds.json").write_text(json.dumps({"model": "m", "trained": [t]}))
    (tmp_path / "ev.json").write_text(json.dumps({"closed_set_gated": seed0_row}))
    g = gate_seeds(
        params, tmp_path / "seeds.json", tmp_path / "ev.json", setup["det"], tmp_path / "gates", progress=False
    )
    gate_file = tmp_path / "gates/seed5.gate.json"
    assert gate_file.is_file() and not (tmp_path / "seeds/seed5.onnx.gate.json").exists()
    assert set(g["closed_set"]) == {"0", "5"} and g["closed_set"]["0"]["delta"] == seed0_row["delta"]
    assert g["closed_set"]["5"]["backend"].startswith("decision-cnn-onnx-camaware-scene+gate-per-dataset")
    assert set(g["gates"]["5"]["tau_by_dataset"]) == {"SynthRoom", "SynthStreet"} and g["summary"]["seeds"] == [0, 5]
    (tmp_path / "ev.json").write_text(json.dumps({"closed_set_gated": None}))
    with pytest.raises(DataError, match="no gated row"):
        gate_seeds(params, tmp_path / "seeds.json", tmp_path / "ev.json", setup["det"], tmp_path / "g2", progress=False)


def test_the_boxs_own_yaw_error_removes_only_the_cuboids_symmetries():
    from refineany3d.experiments.ceilings import box_yaw_error

    long_box, square = [1.0, 3.0], [1.0, 1.05]  # (w, l)
    dy = np.radians([180.0, 90.0, 90.0, 90.0, 20.0, -160.0])
    pred = np.array([long_box, long_box[::-1], long_box, square, long_box, long_box])
    gt = np.array([long_box, long_box, long_box, square, long_box, long_box])
    err, twin = box_yaw_error(dy, pred, gt)
    # flipped: same box; turned 90 with w/l swapped: same box; turned 90 keeping the dims: a real 90;
    # a near-square footprint turned 90: the same wireframe; 20 deg (and -160 = 20 + 180): real 20
    np.testing.assert_allclose(err, [0.0, 0.0, 90.0, 0.0, 20.0, 20.0], atol=1e-9)
    assert twin.tolist() == [False, True, False, True, False, False]


def test_the_visual_head_trains_a_plan_head_beside_the_steps_only_one(tiny, setup, fusion, tmp_path):
    """With visual_head.plans the stage trains per seed the steps-only visual head (the same weights
    as a run without plans) and the visual plan head (backend gain-head-visual-plans) on the same
    states plus the plan copies; every move is a fixed step or a move to a plan's depth whose token
    describes it, scores / dims / yaw never change; the slot states (no scene) never get a plan."""
    from dataclasses import replace

    from refineany3d.config import FilterConfig, GainHeadConfig, Params, VisualHeadConfig
    from refineany3d.decision.export import onnx_bytes
    from refineany3d.decision.model import Arch, DecisionCNN
    from refineany3d.experiments.visual_head import train_visual_heads

    cf = tmp_path / "cf"
    train = sorted((tiny / "Omni3D").glob("*_train.json"))
    for f in train:
        save_results(noisy_predictions(f, 5), cf / f.name)
    val = sorted((tiny / "Omni3D").glob("*_val.json"))
    cnn = tmp_path / "cnn.onnx"
    cnn.write_bytes(onnx_bytes(DecisionCNN(Arch(64, (8, 8, 16), 32)).eval(), 18, {"input_size": "64"}))
    params = Params()
    params.gain_head = GainHeadConfig(hidden=[16], epochs=3, margins=[0.0], min_train_objects=20, min_val_objects=3)
    params.experiments = replace(setup["cfg"], t_max=2, chunk=16)
    params.detector = replace(params.detector, image_root=str(tiny))
    params.scene = replace(params.scene, n_boot=20)
    params.filter = FilterConfig(
        min_footprint_px=8.0, max_truncation=1.0, min_visibility=0.0, min_iou_tight_proj=0.0, max_geom_truncation=1.0
    )
    vh = dict(cnn=str(cnn), slot_max_objects=4, val_slot_max_objects=3, margins_no_score=[0.0, 0.02], seeds=[0])
    run = (train, val, cf, setup["det"], fusion["path"])
    params.visual_head = VisualHeadConfig(**vh)
    plain, _ = train_visual_heads(params, *run, progress=False)
    params.visual_head = VisualHeadConfig(**vh, plans=["fused", "row"])
    models, rec = train_visual_heads(params, *run, progress=False)
    assert (
        set(models) == {"seed0", "plans_seed0"} and rec["plans"] == ["fused", "row"] and set(rec["plans_seeds"]) == {0}
    )
    assert models["seed0"].to_json()["datasets"] == plain["seed0"].to_json()["datasets"]
    assert rec["configurations_tried"] == 2 * (1 + 2)  # per model: 1 margin + 2 no-score margins
    for name, n in rec["train_states_plans"].items():
        assert n >= rec["train_states"][name], name  # the plan copies join the states
    model = models["plans_seed0"]
    assert model.plans == ("fused", "row") and model.datasets
    for name, head in model.datasets.items():
        assert head.mlp.layers[-1][1].shape == (8,), name  # 6 moves + 2 plans
        head.margin = -1.0  # force moves, to exercise them
    dec, preds, res = refine_test_split("vgainhead", model, tmp_path / "vplans.json", tiny, setup["det"])
    assert dec.name == "gain-head-visual-plans" and dec.needs_image
    assert {"step", "plan"} <= set(move_kinds(dec, preds, res))

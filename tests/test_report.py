"""The report builder on small hand-made metrics fixtures: every section is present, pictures are
inlined (no external file), backends carry their stand-in notes, missing inputs are said so."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from refineany3d.report.build import SECTIONS, build_report, summary_lines

DS = ["SynthStreet", "SynthRoom"]
OVERALL = {
    "AP3D": 30.0,
    "AP3D@15": 40.0,
    "AP3D@25": 30.0,
    "AP3D@50": 8.0,
    "AP3D-N": 20.0,
    "AP3D-M": 35.0,
    "AP3D-F": 25.0,
}
CONF = [[5, 1, 0], [1, 3, 1], [0, 1, 4]]


def ap(x: float) -> dict:
    return {
        "overall": {k: v + x for k, v in OVERALL.items()},
        "per_dataset": {d: {"AP3D": 30.0 + x} for d in DS},
        "groups": {},
        "per_category": {"car": 50.0 + x, "chair": 20.0 + x},
    }


def shift(d: float) -> dict:
    return {"DirAcc": d, "FullAcc": d - 10, "n": 17, "confusion_direction": CONF}


def bins() -> dict:
    return {d: [{"lo": 0, "hi": 10, "n": 3, "err": 0.1}, {"lo": 10, "hi": None, "n": 2, "err": 0.2}] for d in DS}


def backend(name: str, note: str, x: float) -> dict:
    return {
        "backend": name,
        "stand_in": note,
        "after": ap(x),
        "delta": {"AP3D": x},
        "kitti_after": {"strict": {"Car": {"3d_R40": {"moderate": 5.0}}}, "loose": {}},
        "termination": {"exit_1st_call_pct": 40.0, "exit_2nd_call_pct": 45.0, "cap_pct": 15.0, "mean_calls": 1.6},
        "change": {"improved_pct": 50.0, "worsened_pct": 30.0},
        "depth_after": {"rel_err_median": 0.08},
        "depth_error_by_distance": bins(),
        "shift": {"detector_boxes": shift(55.0), "depth_only_gt_boxes": shift(80.0)},
    }


def write_fixtures(m: Path, p: Path) -> None:
    cnn = backend("decision-cnn-onnx", "small CNN decision model: the CPU stand-in for the VLM", 1.5)
    vlm = backend("vlm-tiny:models/refiner", "tiny random-init Qwen3-VL trained on CPU — not the paper's model", -0.5)
    closed = {
        "before": ap(0),
        "kitti_before": {"strict": {}, "loose": {}},
        "depth_before": {"rel_err_median": 0.1, "n": 17},
        "depth_error_by_distance_before": bins(),
        "t_max": 2,
        "detector": {"predictions": 17},
        "backends": {"models/decision.onnx": cnn, "vlm:models/refiner": vlm},
        "skipped_backends": [{"spec": "models/decision_coupled.onnx", "reason": "not found"}],
    }
    curve = [{"K": k, "AP3D": 30.0 + k} for k in range(5)]
    conv = {
        "t_max": 2,
        "K": list(range(5)),
        "paper": {
            "exit_1st_call_pct": 37.8,
            "exit_2nd_call_pct": 46.4,
            "cap_pct": 15.8,
            "mean_calls": 1.62,
            "source": "paper",
        },
        "backends": {
            "cnn": {
                "backend": "decision-cnn-onnx",
                "stand_in": "stand-in",
                "curve": curve,
                "self_termination": cnn["termination"],
            }
        },
    }
    auto = {
        "refine_backend": {"spec": "x", "backend": "decision-cnn-onnx", "stand_in": "stand-in"},
        "detectors": {k: {"ap3d": ap(x)} for k, x in (("gt", 0), ("autolabel", -10), ("refined_autolabel", -8))},
        "label_quality_test": {"autolabel": ap(-12), "refined_autolabel": ap(-11)},
        "label_depth_error_train": {
            "autolabel": {"rel_err_median": 0.1, "n": 9},
            "refined_autolabel": {"rel_err_median": 0.09},
        },
    }
    rows = {
        k: {"AP3D": 30.0 + x, "delta": x, "per_dataset": ap(x)["per_dataset"]}
        for k, x in (("baseline", 0), ("oracle_dims", 0.5), ("oracle_depth", 40), ("autolabel_depth", -2))
    }
    oracle = {"matched": 17, "matching": "ann_id", "rows": rows, "paper": {"baseline": 36.0, "oracle_depth": 65.92}}
    for name, obj in (("closed_set", closed), ("convergence", conv), ("autolabel", auto), ("oracle", oracle)):
        (m / f"{name}.json").write_text(json.dumps(obj))
    (p / "gallery").mkdir(parents=True)
    cv2.imwrite(str(p / "gallery" / "00_1_2.png"), np.zeros((20, 20, 3), np.uint8))
    (p / "gallery" / "gallery.json").write_text(
        json.dumps(
            [
                {
                    "file": "00_1_2.png",
                    "category": "car",
                    "backend": "decision-cnn-onnx",
                    "tokens": ["<depth_closer><step_small>", "<depth_ok>"],
                    "depth_in": 10.0,
                    "depth_out": 9.6,
                    "depth_gt": 9.5,
                }
            ]
        )
    )


@pytest.fixture()
def report(tmp_path) -> tuple[str, Path]:
    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    write_fixtures(m, p)
    out = build_report(m, p, tmp_path / "reports" / "index.html", "Test report")
    return out.read_text(), m


def test_every_section_is_present_and_self_contained(report):
    html, _ = report
    for sid in SECTIONS:
        assert f'<section id="{sid}">' in html
    srcs = re.findall(r'src="([^"]+)"', html)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)  # nothing outside the file
    assert len(srcs) == 5  # confusion, depth error, per category, convergence, one gallery picture


def test_backends_are_labelled_with_what_produced_the_number(report):
    html, _ = report
    assert "tiny random-init Qwen3-VL trained on CPU — not the paper&#x27;s model" in html
    assert "the CPU stand-in for the VLM" in html
    assert "&lt;depth_closer&gt;&lt;step_small&gt; → &lt;depth_ok&gt;" in html  # the gallery's tokens
    assert "models/decision_coupled.onnx" in html  # the skipped backend is named


def test_missing_inputs_are_reported_not_hidden(report):
    html, _ = report
    assert "metrics/detector.json</code> is missing" in html and "metrics/refine3d.json</code> is missing" in html


def test_summary_lines_give_the_headline_numbers(report):
    _, m = report
    lines = summary_lines(m)
    assert any(l.startswith("closed-set AP3D: detector 30.0; decision-cnn-onnx 31.5 (+1.50)") for l in lines)
    assert any("exits 1st/2nd/cap 40.0/45.0/15.0 %" in l for l in lines)
    assert summary_lines(m.parent / "nothing") == [f"no experiment metrics found in {m.parent / 'nothing'}"]


def test_the_demo_summary_prints_what_the_demo_size_supports(tmp_path):
    """Refine3D rows with n; a closed-set row only when its CI is narrow enough to tell the sign."""
    from refineany3d.report.demo import CI_TOO_WIDE, demo_lines

    cell = {"DirAcc": 84.2, "FullAcc": 61.0, "DepthErr": 0.2, "n": 180}
    (tmp_path / "refine3d.json").write_text(json.dumps({"decision-cnn-onnx": {"standard": cell, "kitti_real": cell}}))
    row = lambda name, lo, hi: {  # noqa: E731
        "backend": name,
        "after": {"overall": {"AP3D": 30.0}},
        "delta": {"AP3D": 2.0},
        "delta_ci": {"overall": {"delta": 2.0, "lo": lo, "hi": hi}},
    }
    cs = {
        "detector": {"predictions": 120},
        "before": {"overall": {"AP3D": 28.0}},
        "backends": {"a": row("narrow", 0.5, 3.5), "b": row("wide", -15.0, CI_TOO_WIDE)},
    }
    (tmp_path / "closed_set.json").write_text(json.dumps(cs))
    (tmp_path / "gallery").mkdir()
    text = "\n".join(demo_lines(tmp_path, tmp_path, tmp_path / "index.html"))
    assert "standard 84.2 / 61.0 (n 180)" in text and "kitti_real" in text
    assert "narrow: 30.0 (+2.00, 95% CI [+0.50, +3.50])" in text
    assert "wide: not resolved" in text and "30.0 (+2.00, 95% CI [-15" not in text
    assert str((tmp_path / "gallery").resolve()) in text
    missing = "\n".join(demo_lines(tmp_path / "none", tmp_path, tmp_path / "index.html"))
    assert "refine3d.json missing" in missing and "closed_set.json missing" in missing


def test_the_refine_section_shows_the_do_no_harm_table_and_the_kitti_frames(tmp_path):
    import cv2
    import numpy as np

    from refineany3d.report.build import refine_stage_section

    (tmp_path / "pr653__decision").mkdir()
    cv2.imwrite(str(tmp_path / "pr653__decision" / "000008_8.png"), np.zeros((375, 1242, 3), np.uint8))
    line = {"backend": "decision-cnn-onnx", "objects": 6, "moved": 5, "first_ok_pct": 16.7, "median_rel_move": 0.02}
    rf = {
        "detections": {"SynthRoom_test": {**line, "mean_calls": 1.5}},
        "autolabels": {},
        "kitti": {"pr653": {"models/decision.onnx": {**line, "mean_calls": 1.8, "pictures": "pr653__decision"}}},
        "do_no_harm_target_pct": 90.0,
    }
    html = refine_stage_section(rf, tmp_path)
    assert "16.70 ✗" in html  # below the 90 % target, marked
    assert html.count("<figure>") == 1 and "000008_8" in html
    assert "Not run" in refine_stage_section(None)


def test_the_vlm_section_shows_the_recipe_the_cot_quality_and_the_ablation_beside_the_paper(tmp_path):
    from refineany3d.experiments.vlm_ablation import check_orderings, summarise

    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    q = {"n": 8, "distinct_sentence_share": 0.4, "repetitive_share": 0.125, "validator_pass_rate": 0.75}
    ev = {
        "with_cot": {"dir_acc": 0.6, "full_acc": 0.4, "ms_per_object": 120.0, "n": 8, "cot_quality": q},
        "without_cot": {"dir_acc": 0.5, "full_acc": 0.3, "ms_per_object": 12.0, "n": 8},
    }
    s2 = {"label": "tiny random-init", "recipe": "from_scratch", "steps": 10, "samples_per_s": 20.0, "eval": ev}
    runs = {
        "default": {0: {"DirAcc": 60.0, "FullAcc": 40.0}, 1: {"DirAcc": 58.0, "FullAcc": 38.0}},
        "no_cot": {0: {"DirAcc": 55.0, "FullAcc": 35.0}, 1: {"DirAcc": 59.0, "FullAcc": 36.0}},
    }
    budget = {"stage1_steps": 1, "stage2_steps": 2, "batch_size": 8, "seeds": [0, 1], "val_samples": 8}
    ab = {"recipe": "from_scratch", "budget": budget, "rows": summarise(runs), "orderings": check_orderings(runs)}
    (m / "vlm_stage2.json").write_text(json.dumps(s2))
    (m / "vlm_ablation.json").write_text(json.dumps(ab))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    vlm = html[html.index('<section id="vlm">') :]
    assert "<b>from_scratch</b>" in vlm and '<td class="">60.0</td>' in vlm  # recipe, DirAcc with CoT
    assert "75.0" in vlm and "12.5" in vlm  # validator pass, looping share; agreement missing -> "–"
    assert "84.5 / 70.2" in vlm and "89.2 / 76.7" in vlm  # the paper's no-CoT and default rows
    assert "+5.0, -1.0" in vlm and "on the mean only" in vlm  # an ordering one seed contradicts


def test_a_vlm_trained_on_the_bare_action_line_is_reported_as_such_with_its_cot_rows_quality(tmp_path):
    from refineany3d.experiments.vlm_ablation import check_orderings, summarise
    from refineany3d.report.readme import vlm_lines

    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    ev = {"without_cot": {"dir_acc": 0.75, "full_acc": 0.5, "ms_per_object": 7.0, "n": 8}}
    data = {"examples": 16, "used": 16, "cot_share": 0.0, "action_only": 16}
    s2 = {"label": "tiny", "recipe": "from_scratch", "steps": 10, "samples_per_s": 20.0, "eval": ev, "data": data}
    q = {"distinct_sentence_share": 0.5, "repetitive_share": 0.0, "validator_pass_rate": 0.25, "agreement_rate": 1.0}
    runs = {
        "default": {0: {"DirAcc": 70.0, "FullAcc": 40.0}},
        "with_cot": {0: {"DirAcc": 34.0, "FullAcc": 30.0, "cot_quality": q}},
    }
    budget = {"stage1_steps": 1, "stage2_steps": 2, "batch_size": 8, "seeds": [0], "val_samples": 8}
    ab = {"recipe": "from_scratch", "budget": budget, "rows": summarise(runs), "orderings": check_orderings(runs)}
    (m / "vlm_stage2.json").write_text(json.dumps(s2))
    (m / "vlm_ablation.json").write_text(json.dumps(ab))
    vlm = build_report(m, p, tmp_path / "index.html", "t").read_text()
    vlm = vlm[vlm.index('<section id="vlm">') :]
    assert "the bare Action line on every sample" in vlm
    assert "row <b>with_cot</b> (mean over 1 seeds): distinct sentences 50.0 %" in vlm and "validator pass 25.0" in vlm
    line = vlm_lines(s2, ab)[0]
    assert "trained on the bare Action line (no CoT): val DirAcc / FullAcc 75.0 / 50.0 (n 8)" in line
    assert check_orderings(runs)[0]["better"] == "with_cot" and not check_orderings(runs)[0]["holds_every_seed"]


def test_the_real_training_section_shows_both_twins_and_the_per_seed_verdict(tmp_path):
    from refineany3d.experiments.real_training import summarize, verdict

    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    head = {"real_test": {"DirAcc": 70.0, "FullAcc": 50.0}, "standard": {"DirAcc": 88.0, "FullAcc": 75.0}}
    better = {"real_test": {"DirAcc": 80.0, "FullAcc": 60.0}, "standard": {"DirAcc": 87.5, "FullAcc": 74.0}}
    rows = {"geometric": head, "synthetic_seed0": head, "mixed_seed0": better}
    paired = {
        "mixed": {
            "0": {
                "real_test": {"delta": 10.0, "lo": 2.0, "hi": 18.0, "objects": 23},
                "standard": {"delta": -0.5, "lo": -2.0, "hi": 1.0, "objects": 200},
            }
        }
    }
    rt = {
        "note": "CNN decision models (the CPU STAND-IN for the VLM)",
        "budget": {"epochs": 2, "samples_per_epoch": 8000, "real_share": 0.25},
        "sources": [{"dataset": "data/kitti/kitti_tiny101_train.json", "image_root": "x"}],
        "accounting": {
            "real_test": {"objects": 23, "samples": 207},
            "standard": {"objects": 500, "scored_objects": 200},
        },
        "rows": rows,
        "summary": summarize(rows, [0], ["synthetic", "mixed"]),
        "paired_minus_synthetic_DirAcc": paired,
        "verdicts": {"mixed": verdict(paired["mixed"])},
        "variants": {"sim2real_aug": {"noise_sd": 0.03}},
    }
    (m / "real_training.json").write_text(json.dumps(rt))
    nus = {
        "geometric": {"DirAcc": 99.8, "FullAcc": 99.8, "n": 522},
        "models/decision.onnx": {"DirAcc": 65.9, "FullAcc": 42.9, "n": 522},
    }
    (m / "heldout.json").write_text(json.dumps({"accounting": {"objects": 58}, "rows": {"nuscenes": nus}}))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    sec = html[html.index('<section id="real-training">') :]
    assert "80.0 / 60.0" in sec and "88.0 / 75.0" in sec  # mixed on real, synthetic twin on Standard
    assert "+10.0 [+2.0, +18.0]" in sec and "gain on every seed" in sec
    assert "STAND-IN" in sec and "kitti_tiny101_train.json" in sec and "noise_sd" in sec
    from refineany3d.report.readme import real_training_lines

    line = real_training_lines(rt)[0]
    from refineany3d.report.readme import heldout_lines

    assert ">65.9<" in sec and ">42.9<" in sec and "an oracle, not a comparison" in sec
    assert "decision.onnx 65.9 / 42.9" in heldout_lines(json.loads((m / "heldout.json").read_text()))[0]
    assert "synthetic-only 70.0" in line and "mixed 80.0 (vs synthetic: seed 0 +10.00 [+2.00, +18.00]" in line


def test_the_camaware_section_sets_the_twin_beside_the_camera_aware_model(tmp_path):
    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    cam = {
        "context": ["ray_x", "ray_y", "span_x", "span_y", "log_span", "log_depth_over_size"],
        "epochs": 5,
        "train": {"best": {"epoch": 4, "DirAcc": 91.5, "FullAcc": 78.25}},
        "image_only_twin": {"epoch": 5, "DirAcc": 89.27, "FullAcc": 75.25},
    }
    r3d = {
        "decision-cnn-onnx": {"standard": {"DirAcc": 88.98, "FullAcc": 75.71, "DepthErr": 0.09, "n": 9}},
        "decision-cnn-onnx-camaware": {"novel_camera": {"DirAcc": 87.5, "FullAcc": 70.5, "DepthErr": 0.1, "n": 9}},
    }
    cs_backend = backend("decision-cnn-onnx-camaware", "stand-in", -3.0)
    cs_backend["delta_ci"] = {"overall": {"delta": -3.0, "lo": -4.5, "hi": -1.25}}
    cs_backend["iou_change"] = {"improved_pct": 20.0, "worsened_pct": 35.0}
    write_fixtures(m, p)
    cs = json.loads((m / "closed_set.json").read_text())
    cs["backends"]["models/decision_cam.onnx"] = cs_backend
    for name, obj in (("camaware", cam), ("refine3d", r3d), ("closed_set", cs)):
        (m / f"{name}.json").write_text(json.dumps(obj))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    sec = html[html.index('<section id="camaware">') : html.index('<section id="real-training">')]
    assert "91.50 / 78.25" in sec and "89.27 / 75.25" in sec  # val: camera-aware, twin
    assert "88.98 / 75.71" in sec and "87.50 / 70.50" in sec  # Refine3D: twin Standard, camera-aware Novel Camera
    assert "-3.00" in sec and "-4.50" in sec and "20.00 / 35.00" in sec  # closed set with its CI
    assert "log_depth_over_size" in sec and "paired twin" in sec
    from refineany3d.report.readme import camaware_lines

    assert "91.5 / 78.25 vs its image-only twin 89.27 / 75.25" in camaware_lines(cam)[0]
    assert "missing" in camaware_lines(None)[0]


def test_the_detector_box_model_gets_its_own_row_in_the_camaware_section_and_the_readme(tmp_path):
    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    write_fixtures(m, p)
    det = {
        "detbox_rows": 1234,
        "share": 0.5,
        "label_margin": 0.01,
        "train": {"best": {"epoch": 3, "DirAcc": 81.25, "FullAcc": 60.5}},
    }
    closed = backend("models/decision_det.onnx", "stand-in", 1.5)
    closed["delta_ci"] = {"overall": {"delta": 1.5, "lo": 0.25, "hi": 2.75}}
    closed["iou_change"] = {"improved_pct": 30.0, "worsened_pct": 12.5}
    closed["shift"] = {
        "detector_boxes": {"DirAcc": 44.4, "FullAcc": 22.2},
        "detector_boxes_best_action": {"DirAcc": 55.5, "FullAcc": 33.3},
    }
    ev = {
        "closed_set": closed,
        "refine3d": {"backend": "decision-cnn-onnx-det", "splits": {"standard": {"DirAcc": 86.5, "FullAcc": 71.25}}},
    }
    cam = {"context": ["ray_x"], "epochs": 5, "train": {"best": {"epoch": 4, "DirAcc": 91.5, "FullAcc": 78.25}}}
    for name, obj in (("detbox", det), ("detbox_eval", ev), ("camaware", cam)):
        (m / f"{name}.json").write_text(json.dumps(obj))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    sec = html[html.index('<section id="camaware">') : html.index('<section id="real-training">')]
    assert "camera-aware + detector boxes" in sec and "1234 rows" in sec
    assert "86.50 / 71.25" in sec and "30.00 / 12.50" in sec and "55.50 / 33.30" not in sec
    assert all(x in sec for x in ("+1.50", "+0.25", "+2.75", "44.40 / 22.20"))
    from refineany3d.report.readme import detbox_lines

    line = detbox_lines(det, ev)[0]
    assert "ΔAP3D +1.50 [+0.25, +2.75]" in line and "44.4 / 22.2 (best-action labels 55.5 / 33.3)" in line
    assert "standard 86.5 / 71.25" in line and "val 81.25 / 60.5" in line
    assert "missing" in detbox_lines(det, None)[0] and "val gate" not in line
    gated = json.loads(json.dumps(closed))
    gated["backend"], gated["delta"]["AP3D"] = "det+gate-per-dataset", 0.0
    gated["delta_ci"] = {"overall": {"delta": 0.0, "lo": -0.5, "hi": 0.75}}
    ev["closed_set_gated"] = gated
    gate = {"tau_by_dataset": {"SynthRoom": 1.01, "SynthStreet": 0.9}}
    line = detbox_lines(det, ev, gate)[0]
    assert "val gate (one tau per sub-dataset, `metrics/gate_detbox.json`: SynthRoom 1.01, SynthStreet 0.90" in line
    assert "+0.00 [-0.50, +0.75]" in line
    (m / "detbox_eval.json").write_text(json.dumps(ev))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    sec = html[html.index('<section id="camaware">') : html.index('<section id="real-training">')]
    assert "val gate per sub-dataset" in sec and "+0.75" in sec
    closed_sec = html[html.index('<section id="closed-set">') : html.index('<section id="shift">')]
    assert "det+gate-per-dataset" in closed_sec and "models/decision_det.onnx" in closed_sec
    sd = {
        "closed_set": {"0": {"delta": {"AP3D": -7.94}}, "1": {"delta": {"AP3D": -6.5}}},
        "summary": {
            "seeds": [0, 1],
            "mean": -7.22,
            "sd": 1.02,
            "per_dataset": {"SynthRoom": {"up": 0, "zero": 0, "down": 2}},
        },
    }
    assert (
        "seed 0 -7.94, seed 1 -6.50; mean -7.22, sd 1.02; per sub-dataset: SynthRoom 0 up / 0 never moved / 2 down"
        in (detbox_lines(det, ev, gate, sd)[0])
    )
    (m / "detbox_seeds.json").write_text(json.dumps(sd))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    assert "Over 2 decision-model seeds" in html[html.index('<section id="camaware">') :]


def test_the_closed_set_rows_are_ranked_best_first_with_other_stages_rows_merged_in(tmp_path):
    from refineany3d.report.html import ranked_closed_set
    from refineany3d.report.readme import closed_set_lines

    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    write_fixtures(m, p)
    cs = json.loads((m / "closed_set.json").read_text())
    for b in cs["backends"].values():
        b["delta"]["per_dataset"] = {d: 0.5 for d in cs["before"]["per_dataset"]}
    det = json.loads(json.dumps(next(iter(cs["backends"].values()))))
    det["backend"], det["delta"]["AP3D"] = "decision-cnn-onnx-camaware (decision_det.onnx)", 99.0
    det["after"]["overall"]["AP3D"] = cs["before"]["overall"]["AP3D"] + 99.0  # scored against the same detector
    ranked = ranked_closed_set(cs, det, None)
    deltas = [b["delta"]["AP3D"] for b in ranked["backends"].values()]
    assert deltas == sorted(deltas, reverse=True) and deltas[0] == 99.0
    assert len(ranked["backends"]) == len(cs["backends"]) + 1 and ranked_closed_set(None, det) is None
    lines = closed_set_lines(ranked)
    first = next(i for i, line in enumerate(lines) if line.startswith("| the detector"))
    assert lines[first + 1].startswith("| decision-cnn-onnx-camaware (decision_det.onnx) |")


def test_the_scene_aware_model_gets_a_fourth_row_a_readme_line_and_joins_the_ranked_closed_set(tmp_path):
    m, p = tmp_path / "metrics", tmp_path / "plots"
    m.mkdir()
    write_fixtures(m, p)
    cs = json.loads((m / "closed_set.json").read_text())
    names = list(cs["before"]["per_dataset"])
    for b in cs["backends"].values():
        b["delta"]["per_dataset"] = {d: 0.5 for d in names}
    (m / "closed_set.json").write_text(json.dumps(cs))
    closed = backend("models/decision_scene.onnx", "stand-in", 77.5)
    closed["backend"] = "decision-cnn-onnx-camaware-scene (decision_scene.onnx)"
    closed["delta_ci"] = {"overall": {"delta": 77.5, "lo": 70.25, "hi": 80.75}}
    closed["delta"]["per_dataset"] = dict(zip(names, (1.25, -0.5)))
    gated = json.loads(json.dumps(closed))
    gated["backend"], gated["delta"]["AP3D"] = "scene+gate-per-dataset", 66.5
    ev = {
        "closed_set": closed,
        "closed_set_gated": gated,
        "refine3d": {"backend": "x-scene", "splits": {"standard": {"DirAcc": 85.5, "FullAcc": 70.25}}},
    }
    sc = {"train": {"best": {"epoch": 2, "DirAcc": 83.75, "FullAcc": 66.5}}}
    cam = {"context": ["ray_x"], "epochs": 5, "train": {"best": {"epoch": 4, "DirAcc": 91.5, "FullAcc": 78.25}}}
    samples = {"fused_direction_agrees_with_label": 71.58}
    for name, obj in (("scenecnn", sc), ("scenecnn_eval", ev), ("camaware", cam), ("scene_samples", samples)):
        (m / f"{name}.json").write_text(json.dumps(obj))
    html = build_report(m, p, tmp_path / "index.html", "t").read_text()
    sec = html[html.index('<section id="camaware">') : html.index('<section id="real-training">')]
    assert "camera-aware + detector boxes + scene inputs" in sec and "71.58 %" in sec
    assert "85.50 / 70.25" in sec and all(x in sec for x in ("+77.50", "+70.25", "+80.75", "+66.50"))
    closed_sec = html[html.index('<section id="closed-set">') : html.index('<section id="shift">')]
    assert closed_sec.index("decision_scene.onnx") < closed_sec.index("scene+gate-per-dataset")  # best first
    from refineany3d.report.readme import results_block, scenecnn_lines

    line = scenecnn_lines(sc, ev, {"tau_by_dataset": {"SynthRoom": 0.9}})[0]
    assert f"ΔAP3D +77.50 [+70.25, +80.75] ({names[0]} +1.25, {names[1]} -0.50)" in line
    assert "`metrics/gate_scenecnn.json`: SynthRoom 0.90) +66.50" in line and "standard 85.5 / 70.25" in line
    assert "missing" in scenecnn_lines(sc, None)[0]
    block = results_block(m)
    rows = [r for r in block.splitlines() if r.startswith("| ")]
    assert "decision_scene.onnx" in rows[2]  # header, the detector, then the best row


def test_benchmark_rows_kept_from_an_earlier_run_are_marked():
    from refineany3d.report.readme import bench_lines

    br = {
        "threads": 2,
        "cpu_count": 2,
        "load_avg_1m": 1.5,
        "run": "B",
        "backends": {"new": {"loop_ms": 6.0, "loop_cpu_ms": 7.0, "run": "B"}, "old": {"loop_ms": 1.0}},
    }
    line = bench_lines(br, None)[0]
    assert "new 6.0 ms" in line and "old† 1.0 ms" in line and "earlier run" in line
    br["backends"].pop("old")
    assert "†" not in bench_lines(br, None)[0]


def test_gate_taus_read_from_a_record_or_a_one_model_metrics_file():
    from refineany3d.report.readme import tau_text

    rec = {"tau_by_dataset": {"SynthRoom": 0.5, "SynthStreet": 1.01}}
    assert tau_text(rec) == tau_text({"models/m.onnx": rec}) == "SynthRoom 0.50, SynthStreet 1.01"
    assert tau_text(None) == "" == tau_text({"a": rec, "b": rec})


def test_a_seeds_file_whose_seed_0_is_not_its_stages_row_is_marked_stale():
    from refineany3d.report.readme import seeds_text

    cell = {"delta": {"AP3D": -7.94}}
    sd = {
        "closed_set": {"0": cell, "1": {"delta": {"AP3D": -7.72}}},
        "summary": {"seeds": [0, 1], "mean": -7.83, "sd": 0.16, "per_dataset": {}},
    }
    assert "(†)" not in seeds_text(sd, seed0=-7.94) and "(†)" not in seeds_text(sd)
    text = seeds_text(sd, seed0=-6.88)
    assert "(†) Not re-run" in text and "(-7.94)" in text and "(-6.88)" in text

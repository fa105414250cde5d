"""The report (stage `report`, `refineany3d report`): one self-contained HTML page a person reads.

    from refineany3d.report.build import build_report, summary_lines
    build_report("metrics", "plots", "reports/index.html", title)

It reads the experiments' metrics files (metrics/closed_set.json, autolabel.json,
convergence.json, oracle.json, detector.json, coupled.json, autolabel_labels.json,
refine3d.json when present) and the gallery (plots/gallery/), draws the figures with matplotlib
(refineany3d.report.figures) and inlines every picture as base64, so the one file is the whole
report. Every table names the backend that produced each number, with its stand-in note (the
CNN decision model is the CPU stand-in for the VLM; the tiny VLM is "tiny random-init Qwen3-VL
trained on CPU — not the paper's model"). A missing metrics file gives a section that says so.
Sections (element ids): summary, provenance, detector, closed-set, shift, depth-error,
per-category, convergence, autolabel, oracle, refine3d, gallery.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

from ..io.atomic import atomic_write_text
from . import figures
from .camaware import camaware_section
from .html import (
    best_val_backend,
    esc,
    img,
    load,
    load_refine3d,
    missing,
    num,
    ranked_closed_set,
    section,
    table,
    visual_head_rows,
)
from .readme import bench_lines, detbox_rows, seed_grid_lines, stale_mark, stale_note
from .real import real_training_section
from .vlm import vlm_section

SECTIONS = (
    "summary",
    "provenance",
    "detector",
    "ceilings",
    "closed-set",
    "shift",
    "depth-error",
    "per-category",
    "convergence",
    "autolabel",
    "refine",
    "oracle",
    "refine3d",
    "camaware",
    "real-training",
    "vlm",
    "gallery",
)
CSS = """body{font-family:system-ui,sans-serif;max-width:1150px;margin:24px auto;padding:0 16px;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:2em}
table{border-collapse:collapse;margin:8px 0;font-size:13px}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f2f2f2}td.l,th.l{text-align:left}.pos{color:#0a7d00}.neg{color:#b00000}.note{color:#666;font-size:12px}
.gallery{display:flex;flex-wrap:wrap;gap:10px}.gallery figure{margin:0;width:260px;font-size:12px}
.gallery img{width:260px;border:1px solid #aaa}img.fig{max-width:100%}code{background:#f5f5f5;padding:0 3px}
.missing{color:#b00000}"""


def backend_label(b: dict) -> str:
    note = f'<br><span class="note">{esc(b["stand_in"])}</span>' if b.get("stand_in") else ""
    return f"<b>{esc(b['backend'])}</b>{note}"


# ---------------------------------------------------------------- sections


def detector_section(det: dict | None) -> str:
    if det is None:
        return missing("metrics/detector.json")
    v = det.get("final_val") or {}
    rows = [
        ["model", esc(det.get("model"))],
        ["training labels", esc(det.get("labels"))],
        ["training objects (left out)", f"{det['train']['objects']} ({det['train']['rejects']})"],
        ["parameters", esc(det.get("parameters"))],
        ["train time (s, shared 2-core CPU)", esc(det.get("train_seconds"))],
        ["val median |z - z*| / z*", esc(v.get("depth_rel_err_median"))],
        ["val median dims |log ratio|", esc(v.get("dims_log_err_median"))],
        ["val median yaw error (deg, mod 180)", num(v.get("yaw_err_deg_median"))],
        ["test-time 2D boxes", esc(det.get("boxes2d"))],
    ]
    return (
        "<p>The small monocular 3D detector of this project (refineany3d.detector): a CNN on the 2D box crop "
        "+ focal-normalised box geometry + a category embedding, predicting log-depth, log-dims, the "
        "allocentric yaw and tilt and the projected-centre offset. It is the upstream detector whose boxes are "
        "refined (the paper uses MonoCoP / Cube R-CNN / DetAny3D).</p>" + table(["quantity", "value"], rows, 2)
    )


def ap_row(label: str, res: dict, datasets: list[str], base: dict | None = None) -> list[str]:
    o = res["overall"]
    cells = [label, num(o["AP3D"])]
    if base is not None:
        cells.append(num(round(o["AP3D"] - base["overall"]["AP3D"], 2) if o["AP3D"] is not None else None, True))
    else:
        cells.append("")
    cells += [num(o[k]) for k in ("AP3D@15", "AP3D@25", "AP3D@50", "AP3D-N", "AP3D-M", "AP3D-F")]
    cells += [num(res["per_dataset"].get(d, {}).get("AP3D")) for d in datasets]
    return cells


def kitti_cells(k: dict | None) -> list[str]:
    out = []
    for overlaps in ("strict", "loose"):
        r = (k or {}).get(overlaps) or {}
        out += [num(r.get(c, {}).get("3d_R40", {}).get("moderate")) for c in ("Car", "Pedestrian", "Cyclist")]
    return out


def protocol_notes(cs: dict | None, m: Path) -> list[str]:
    """The protocol's lines beside the closed-set table: the gain head's seed grid (mean, sd, min), how
    many configurations each tuned backend tried on val, and the CPU cost of the loop (benchmarks/refine.py)."""
    tried = {
        "scene fusion": (load(m, "fusion.json") or {}).get("selection", {}).get("configurations_tried"),
        "scene regressor": (load(m, "scene_regressor.json") or {}).get("selection", {}).get("configurations_tried"),
        "gain head (all seeds)": (load(m, "gain_head.json") or {}).get("configurations_tried"),
    }
    counts = "; ".join(f"{k} {v}" for k, v in tried.items() if v)
    lines = seed_grid_lines(cs) + (
        [f"* Configurations tried on val (each scored on test once): {counts}."] if counts else []
    )
    return lines + bench_lines(load(m, "bench_refine.json"), None)


def closed_set_section(cs: dict | None, notes: list[str] = ()) -> str:
    if cs is None:
        return missing("metrics/closed_set.json")
    datasets = list(cs["before"]["per_dataset"])
    head = ["predictions", "AP3D", "Δ", "@15", "@25", "@50", "near", "medium", "far"] + datasets
    rows = [ap_row(f"detector ({cs['detector']['predictions']} boxes, GT 2D boxes)", cs["before"], datasets)]
    before = cs["before"]["overall"]["AP3D"]
    rows += [
        ap_row(backend_label(b) + stale_mark(b, before), b["after"], datasets, cs["before"])
        for b in cs["backends"].values()
    ]
    notes = [*notes, *filter(None, [stale_note(cs)])]
    krows = [["detector"] + kitti_cells(cs.get("kitti_before"))]
    krows += [[backend_label(b)] + kitti_cells(b.get("kitti_after")) for b in cs["backends"].values()]
    trows = [
        [
            backend_label(b),
            num(b["termination"]["exit_1st_call_pct"]),
            num(b["termination"]["exit_2nd_call_pct"]),
            num(b["termination"]["cap_pct"]),
            num(b["termination"]["mean_calls"]),
            num(b["change"]["improved_pct"]),
            num(b["change"]["worsened_pct"]),
            num(b["depth_after"].get("rel_err_median")),
        ]
        for b in cs["backends"].values()
    ]
    skipped = "".join(
        f"<li><code>{esc(s['spec'])}</code>: {esc(s['reason'])}</li>" for s in cs.get("skipped_backends", [])
    )
    notes_html = "".join(f"<li>{esc(n.lstrip('* '))}</li>" for n in notes)
    return (
        "<p>The detector's test predictions (all sub-datasets pooled, Omni3D AP3D protocol; "
        "refineany3d.eval.omni3d) before and after depth refinement with T<sub>max</sub> = "
        f"{cs['t_max']}. Only the depth moves, along each box's camera ray.</p>"
        + table(head, rows)
        + (f"<ul class='note'>{notes_html}</ul>" if notes_html else "")
        + (ci_table(cs) if any("delta_ci" in b for b in cs["backends"].values()) else "")
        + "<h3>KITTI AP3D R40 (moderate) of the street set, via <code>convert to-kitti</code></h3>"
        "<p class='note'>strict = the official overlaps (Car 0.7, Pedestrian / Cyclist 0.5); loose = 0.5 / 0.25.</p>"
        + table(
            ["predictions", "Car strict", "Ped. strict", "Cyc. strict", "Car loose", "Ped. loose", "Cyc. loose"], krows
        )
        + "<h3>Self-termination and depth change</h3>"
        + table(
            [
                "backend",
                "exit 1st call %",
                "exit 2nd call %",
                "cap %",
                "mean calls",
                "improved %",
                "worsened %",
                "median |d-d*|/d* after",
            ],
            trows,
        )
        + f"<p class='note'>Before refinement: median |d-d*|/d* = {num(cs['depth_before'].get('rel_err_median'))} "
        f"over {cs['depth_before'].get('n')} matched boxes. Paper (VLM): exits 37.8 / 46.4 / 15.8 %, 1.62 calls.</p>"
        + (f"<p>Skipped backends:</p><ul>{skipped}</ul>" if skipped else "")
    )


CEILING_LABELS = {
    "detector": "detector (no refinement)",
    "a_gt_depth_on_ray": "(a) GT depth on the box's own ray",
    "b_perfect_visual_judge": "(b) perfect visual judge (wireframe fitted to the GT projection)",
    "c_shrunk_visual_judge": "(c) (b)'s move x w (val-optimal)",
    "d_scene_fusion": "(d) scene fusion, plane fitted from the detector's boxes (the backend)",
    "d_scene_fusion_oracle_plane": "(d') scene fusion, plane fitted to the GT boxes (oracle)",
}


INFORMATION_LABELS = {
    "category": "category",
    "dims_prior": "log(dims / prior)",
    "category+dims": "category + dims",
    "box2d": "2D box vs projection",
    "scene": "scene fusion's move",
    "scene+all": "scene + category + dims + 2D box",
}


def information_table(info: dict | None) -> str:
    """Out-of-sample R^2 of the detector's log-depth error per input set (ceilings.json
    input_information, experiments.error_inputs)."""
    if not info:
        return ""
    names = [n for n, v in info.items() if isinstance(v, dict)]
    rows = [
        [label] + [f"{num(info[n][k]['r2_test'])} ({num(info[n][k]['median_abs_test'])})" for n in names]
        for k, label in INFORMATION_LABELS.items()
    ]
    rows.append(["none (val mean)"] + [f"0 ({num(info[n]['median_abs_test_none'])})" for n in names])
    return (
        "<h3>What each candidate input explains of the depth error "
        "(linear, fitted on val; test R² and median |residual|)</h3>"
        + table(["inputs"] + [f"{n} (n {info[n]['n_test']})" for n in names], rows)
        + "<p class='note'>The target is log(d_gt / d) of each matched detector box. An R² near or below 0 means "
        "the inputs carry nothing a refiner could use; the scene fusion's move is what the scene-aware models "
        "already read.</p>"
    )


def ceilings_section(ce: dict | None, fu: dict | None) -> str:
    """What depth-only refinement could reach (metrics/ceilings.json) and the fusion's val calibration."""
    if ce is None:
        return missing("metrics/ceilings.json")
    datasets = list(ce["test"]["rows"]["detector"]["per_dataset"])
    rows = []
    for key, label in CEILING_LABELS.items():
        if key in ce["test"]["rows"]:
            v, t = ce["val"]["rows"][key], ce["test"]["rows"][key]
            rows.append([label, num(v["AP3D"]), num(t["AP3D"])] + [num(t["per_dataset"].get(d)) for d in datasets])
    erows = [
        [
            n,
            str(e["n"]),
            num(e["corr_depth_err_size_err"]),
            num(e["depth_log_err_rms"]),
            num(e["size_log_err_rms"]),
            num(e["yaw_err_median_deg"]),
            num(e["yaw_err_median_mod180_deg"]),
            num(e["yaw_err_median_mod90_deg"]),
            num(e.get("yaw_err_median_box_deg")),
            num(e.get("yaw_over_30deg_symmetric_pct")),
            num(e.get("yaw_over_30deg_real_pct")),
        ]
        for n, e in ce["test"]["errors"].items()
    ]
    from .figures import ceilings_figure

    out = (
        "<p>Geometry only, no model: the AP3D each kind of depth-only refiner of the detector's boxes could reach "
        f"(w = {num(ce['test']['w'])}, fitted on val).</p>"
        + img(ceilings_figure(ce["test"]["rows"], CEILING_LABELS), "ceilings: test AP3D per sub-dataset")
        + table(["refiner", "val AP3D", "test AP3D"] + [f"test {d}" for d in datasets], rows)
        + "<h3>The detector's errors as a refiner meets them (test)</h3>"
        + table(
            [
                "sub-dataset",
                "n",
                "corr(depth err, size err)",
                "log-depth RMS",
                "log-size RMS",
                "yaw err median",
                "mod 180°",
                "mod 90°",
                "the box's own (symmetry removed)",
                "% > 30° only by symmetry",
                "% > 30° real",
            ],
            erows,
        )
        + "<p class='note'>A cuboid turned by 180°, or by 90° with w and l swapped, is the same box and draws the "
        "same wireframe: no refiner can see that part of the yaw error. The box's own error reads each prediction "
        "both ways and keeps the reading whose w and l match the GT's (on a near-square footprint, the smaller "
        "error); mod 90° folds every box, square or not, and so understates the error.</p>"
        + information_table(ce.get("input_information"))
    )
    if fu:
        crows = [
            [
                n,
                num(c.get("shrink")),
                "never" if c.get("never_move") else num(c.get("margin")),
                num(c.get("val_AP3D_detector")),
                num(c.get("val_AP3D")),
                num((c.get("val_delta_ci") or {}).get("lo")),
                num((c.get("val_delta_ci") or {}).get("hi")),
            ]
            for n, c in fu["selection"]["chosen"].items()
        ]
        out += (
            "<h3>Scene fusion: the val calibration</h3>"
            + table(
                ["sub-dataset", "shrink", "margin", "val AP3D detector", "val AP3D fused", "val Δ CI lo", "hi"], crows
            )
            + f"<p class='note'>{fu['selection']['configurations_tried']} configurations tried on val; the test split "
            "is scored once, in the closed-set table.</p>"
        )
    return out


def ci_table(cs: dict) -> str:
    """Paired image-bootstrap 95 % CIs of each backend's ΔAP3D, and its effect on 3D IoU."""
    datasets = list(cs["before"]["per_dataset"])
    rows = []
    for b in cs["backends"].values():
        ci, io = b.get("delta_ci") or {}, b.get("iou_change") or {}
        cell = lambda k, ci=ci: (
            f"{num(ci[k]['delta'], True)} [{num(ci[k]['lo'], True)}, {num(ci[k]['hi'], True)}]" if ci.get(k) else ""
        )
        rows.append(
            [backend_label(b), cell("overall")]
            + [cell(d) for d in datasets]
            + [
                num(io.get("mean_delta_iou"), True),
                num(io.get("improved_pct")),
                num(io.get("worsened_pct")),
                num(io.get("unchanged_pct")),
            ]
        )
    return "<h3>ΔAP3D with paired image-bootstrap 95 % CIs, and the change of 3D IoU with GT</h3>" + table(
        ["backend", "Δ overall [CI]"]
        + [f"Δ {d}" for d in datasets]
        + ["mean ΔIoU", "IoU up %", "IoU down %", "unchanged %"],
        rows,
    )


def shift_section(cs: dict | None, coupled: dict | None, gate: dict | None = None) -> str:
    if cs is None:
        return missing("metrics/closed_set.json")
    rows, panels = [], {}
    for b in cs["backends"].values():
        s = b["shift"]
        dep = s.get("depth_only_ap3d", {})
        dom = s.get("detector_boxes_by_domain", {})
        dom_cells = [
            num(dom[k]["DirAcc"]) + f"<br><span class='note'>n {esc(dom[k]['n'])}</span>" if k in dom else "–"
            for k in ("in_training_domain", "occluded_truncated_or_small")
        ]
        dep_ap = f"{num(dep['before']['AP3D'])} → {num(dep['after']['AP3D'])}" if dep else "–"
        best = s.get("detector_boxes_best_action")
        best_cell = f"{num(best['DirAcc'])} / {num(best['FullAcc'])}" if best else "–"
        rows.append(
            [
                backend_label(b),
                num(s["depth_only_gt_boxes"]["DirAcc"]),
                num(s["detector_boxes"]["DirAcc"]),
                num(round(s["detector_boxes"]["DirAcc"] - s["depth_only_gt_boxes"]["DirAcc"], 2), True),
                *dom_cells,
                num(s["depth_only_gt_boxes"]["FullAcc"]),
                num(s["detector_boxes"]["FullAcc"]),
                best_cell,
                dep_ap,
                f"{num(cs['before']['overall']['AP3D'])} → {num(b['after']['overall']['AP3D'])}",
                esc(s["detector_boxes"]["n"]),
            ]
        )
        panels[f"{b['backend']}: depth-only"] = s["depth_only_gt_boxes"]["confusion_direction"]
        panels[f"{b['backend']}: detector boxes"] = s["detector_boxes"]["confusion_direction"]
    body = (
        "<p>Paper App. A.2 explains the classifier's failure by a distribution shift: it is trained on GT boxes "
        "whose only error is depth, while a detector's boxes carry coupled errors in depth, dims, orientation "
        "and position. Measured here on the same test objects, with the same depth errors: "
        "<b>depth-only</b> = the GT box moved along its ray to the detector's depth; <b>detector boxes</b> = the "
        "detector's own boxes. Label = the direction to the GT depth (target_action((d − d*) / s_obj)).</p>"
        + table(
            [
                "backend",
                "DirAcc depth-only",
                "DirAcc detector",
                "shift",
                "DirAcc detector, in training domain",
                "DirAcc detector, occluded / truncated / small",
                "FullAcc depth-only",
                "FullAcc detector",
                "DirAcc / FullAcc detector, best-action labels",
                "AP3D depth-only: before → after",
                "AP3D detector: before → after",
                "n",
            ],
            rows,
        )
        + "<p class='note'>The depth-only AP3D columns refine the GT boxes placed at the detector's depths (the "
        "matched, evaluated objects only): what the same refiner does when depth is the only error. "
        "<b>In training domain</b> = the GT object passes the training filter (visibility >= 0.8, truncation "
        "<= 0.05, 2D box >= 32 px): an occluded or truncated object's crop frames only its visible part, "
        "which no training crop does. <b>Best-action labels</b>: the label is the action (of the 7) that raises the "
        "box's 3D IoU with GT the most, <code>&lt;depth_ok&gt;</code> when none does; with the detector's dims "
        "and yaw errors this is often not the direction to the GT depth.</p>"
    )
    body += factor_table(cs)
    if coupled is not None:
        body += coupled_table(coupled)
    if gate is not None:
        body += gate_table(gate)
    return body + img(figures.confusion_figure(panels), "direction confusion matrices")


def factor_table(cs: dict) -> str:
    """Which detector error hides the depth cue (closed_set.json shift.error_factors)."""
    rows, names = [], []
    for b in cs["backends"].values():
        f = b["shift"].get("error_factors")
        if not f:
            continue
        names = names or list(f)
        rows.append([backend_label(b)] + [f"{num(f[k]['DirAcc'])} / {num(f[k]['FullAcc'])}" for k in names])
    if not rows:
        return ""
    n = next(iter(cs["backends"].values()))["shift"]["error_factors"][names[0]]["n"]
    return (
        "<h3>Which of the detector's errors hides the depth cue</h3><p>First-step DirAcc / FullAcc on the "
        f"{esc(n)} matched objects inside the training domain: the GT box placed at the detector's depth (on its "
        "own ray), then the detector's dims, rotation or projected position put back one at a time. Label = "
        "the direction to the GT depth. A dims error of a few percent looks, in the crop, like a depth error "
        "of the same size.</p>" + table(["backend"] + names, rows)
    )


def gate_table(gate: dict) -> str:
    taus = sorted({t for r in gate.values() for t in r["val_AP3D_by_tau"]}, key=float)
    rows = [
        [f"<b>{esc(r['backend'])}</b> ({esc(Path(r['model']).name)})", num(r["tau"]), num(r["val_AP3D_detector"])]
        + [num(r["val_AP3D_by_tau"].get(t)) for t in taus]
        for r in gate.values()
    ]
    return (
        "<h3>The abstention gate (calibrated on the val split)</h3><p>A move is kept only when the model gives "
        "its direction a probability >= tau, else <code>&lt;depth_ok&gt;</code>; tau is the value with the best "
        "val AP3D (1.01 = never move). Val AP3D by tau:</p>"
        + table(["model", "tau", "val AP3D detector"] + [f"tau {t}" for t in taus], rows)
    )


def coupled_table(c: dict) -> str:
    rows = [
        [
            esc(name),
            esc(r["n"]),
            num(r["depth_err_over_s_obj_median"]),
            num(r["depth_ok_share_pct"]),
            num(r["dims_log_abs_median"]),
            num(r["yaw_abs_err_deg_median"]),
            num(r["tilt_err_deg_median"]),
            num(r["offset_abs_median_box_units"]),
        ]
        for name, r in c["detector_residuals_val"].items()
    ]
    s = c["samples"]
    return (
        "<h3>The coupled-perturbation decision model (closing the shift)</h3>"
        f"<p>Same samples, same crops, same targets' definition; each sample's box also takes one of the detector's "
        f"own val-split residuals (dims, yaw + tilt, projected position; target = the depth correction). "
        f"{s['jittered']} of {s['samples']} samples jittered ({s['target_changed']} targets changed). "
        f"Its own val DirAcc {num(c['train']['best']['DirAcc'])}, FullAcc {num(c['train']['best']['FullAcc'])}. "
        "The detector's error spread on val (medians):</p>"
        + table(
            [
                "sub-dataset",
                "n",
                "|d-d*|/s_obj",
                "ok share %",
                "|log dims|",
                "yaw (deg)",
                "tilt (deg)",
                "offset (box units)",
            ],
            rows,
        )
    )


def depth_error_section(cs: dict | None) -> str:
    if cs is None:
        return missing("metrics/closed_set.json")
    variants = {
        "detector": cs["depth_error_by_distance_before"],
        **{b["backend"]: b["depth_error_by_distance"] for b in cs["backends"].values()},
    }
    return "<p>Median relative depth error |d − d*| / d* of the matched test boxes per GT-distance bin.</p>" + img(
        figures.depth_error_figure(variants), "depth error vs distance"
    )


def per_category_section(cs: dict | None, max_categories: int) -> str:
    if cs is None:
        return missing("metrics/closed_set.json")
    before = cs["before"]["per_category"]
    order = [c for c, v in sorted(before.items(), key=lambda kv: -(kv[1] or 0)) if v is not None][:max_categories]
    after = {b["backend"]: b["after"]["per_category"] for b in cs["backends"].values()}
    return img(figures.per_category_figure(before, after, order), "per-category AP3D")


def convergence_section(cv: dict | None) -> str:
    if cv is None:
        return missing("metrics/convergence.json")
    curves = {b["backend"]: b["curve"] for b in cv["backends"].values()}
    ks = cv["K"]
    rows = [[backend_label(b)] + [num(c["AP3D"]) for c in b["curve"]] for b in cv["backends"].values()]
    trows = [
        [
            backend_label(b),
            num(b["self_termination"]["exit_1st_call_pct"]),
            num(b["self_termination"]["exit_2nd_call_pct"]),
            num(b["self_termination"]["cap_pct"]),
            num(b["self_termination"]["mean_calls"]),
        ]
        for b in cv["backends"].values()
    ]
    p = cv["paper"]
    trows.append(
        [
            f"paper ({esc(p['source'])})",
            num(p["exit_1st_call_pct"]),
            num(p["exit_2nd_call_pct"]),
            num(p["cap_pct"]),
            num(p["mean_calls"]),
        ]
    )
    return (
        "<p>AP3D after exactly K steps (no self-termination; K = 0 is the detector), and the exits under "
        f"self-termination with T<sub>max</sub> = {cv['t_max']}.</p>"
        + img(figures.convergence_figure(curves), "convergence curve")
        + table(["backend"] + [f"K={k}" for k in ks], rows)
        + table(["backend", "exit 1st call %", "exit 2nd call %", "cap %", "mean calls"], trows)
    )


def small_jpeg(path: Path, width: int = 620) -> bytes:
    """A picture re-encoded as a JPEG of `width` px (KITTI frames are 1242 px wide PNGs)."""
    import cv2

    im = cv2.imread(str(path))
    if im is None:
        return b""
    h, w = im.shape[:2]
    if w > width:
        im = cv2.resize(im, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    return cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()


def kitti_pictures(rf: dict, pictures: Path, per_backend: int = 2) -> str:
    """The first frames of each KITTI root x backend, before (red) and after (green)."""
    figs = []
    for name, row in rf["kitti"].items():
        for v in row.values():
            folder = pictures / (v.get("pictures") or "")
            if not v.get("pictures") or not folder.is_dir():
                continue
            for f in sorted(folder.glob("*.png"))[:per_backend]:
                caption = f"<b>{esc(name)}</b> [{esc(v['backend'])}] {esc(f.stem)}"
                figs.append(f"<figure>{img(small_jpeg(f), f.name, '')}<figcaption>{caption}</figcaption></figure>")
    if not figs:
        return ""
    return (
        "<p>Real KITTI frames: Point-GNN's boxes in <span style='color:#d00'>red</span>, after refinement in "
        f"<span style='color:#080'>green</span> (all frames: <code>{esc(pictures)}</code>).</p>"
        f"<div class='gallery'>{''.join(figs)}</div>"
    )


def refine_stage_section(rf: dict | None, pictures: Path | None = None) -> str:
    """The refine stage's outputs (data/refined): per file the backend, objects, moved, first-call
    <depth_ok> share; and the do-no-harm check on real KITTI LiDAR boxes, with its pictures."""
    if rf is None:
        return missing("metrics/refine.json")
    rows = [
        [
            f"{group}: {name}",
            esc(v["backend"]),
            str(v["objects"]),
            str(v["moved"]),
            num(v["first_ok_pct"]),
            num(v["median_rel_move"]),
            num(v["mean_calls"]),
        ]
        for group in ("detections", "autolabels")
        for name, v in rf[group].items()
    ]
    target = rf["do_no_harm_target_pct"]
    krows = [
        [
            esc(name),
            esc(v["backend"]),
            str(v["objects"]),
            str(v["moved"]),
            num(v["first_ok_pct"]) + (" ✓" if v["first_ok_pct"] >= target else " ✗"),
            num(v["median_rel_move"]),
        ]
        for name, row in rf["kitti"].items()
        for v in row.values()
    ]
    head = ["file", "backend", "objects", "moved", "1st call <depth_ok> %", "median |Δz| / z", "calls"]
    return (
        "<p>Stage <code>refine</code> writes the refined predictions (Omni3D results JSON + a Parquet trace per "
        "file) under <code>data/refined/</code>; <code>retrain</code> trains on its refined auto-labels and "
        "<code>evaluate</code> scores its refined test auto-labels.</p>"
        + table(head, rows)
        + f"<h3>Do no harm: LiDAR boxes on real KITTI frames</h3><p>Point-GNN's boxes are already accurate; a "
        f"refiner should answer <code>&lt;depth_ok&gt;</code> at its first call for at least {num(target)} % of "
        "them. A scene backend without a model for KITTI never moves (by design, not by judgement).</p>"
        + table(["frames", "backend", "objects", "moved", "1st call <depth_ok> %", "median |Δz| / z"], krows)
        + (kitti_pictures(rf, pictures) if pictures is not None else "")
    )


def autolabel_section(al: dict | None, labels: dict | None) -> str:
    if al is None:
        return missing("metrics/autolabel.json")
    names = {"gt": "GT labels", "autolabel": "auto-labels", "refined_autolabel": "refined auto-labels"}
    datasets = list(al["detectors"]["gt"]["ap3d"]["per_dataset"])
    rows = [
        ap_row(
            f"detector trained on {names[k]}", v["ap3d"], datasets, al["detectors"]["gt"]["ap3d"] if k != "gt" else None
        )
        for k, v in al["detectors"].items()
    ]
    q = al["label_quality_test"]
    qrows = [
        ap_row("auto-labels (test) as predictions", q["autolabel"], datasets),
        ap_row("refined auto-labels (test)", q["refined_autolabel"], datasets, q["autolabel"]),
    ]
    e = al["label_depth_error_train"]
    rb = al["refine_backend"]
    body = (
        f"<p>Paper §5.4: the same detector recipe trained on GT labels, on the auto-labeler's pseudo-labels "
        f"(2D boxes lifted with a depth map degraded like a depth foundation model) and on the pseudo-labels "
        f"refined by <b>{esc(rb['backend'])}</b> <span class='note'>{esc(rb.get('stand_in', ''))}</span>; "
        "AP3D on the test files.</p>"
        + table(["training labels", "AP3D", "Δ vs GT", "@15", "@25", "@50", "near", "medium", "far"] + datasets, rows)
        + "<h3>The pseudo-labels themselves</h3>"
        + table(["labels", "AP3D", "Δ", "@15", "@25", "@50", "near", "medium", "far"] + datasets, qrows)
        + f"<p>Training-label depth error (median |z − z*| / z*): auto-labels {num(e['autolabel']['rel_err_median'])}, "
        f"refined {num(e['refined_autolabel']['rel_err_median'])} (n = {e['autolabel']['n']}).</p>"
    )
    et = al.get("label_depth_error_test")
    if et:
        body += (
            f"<p>Test-label depth error: auto-labels {num(et['autolabel']['rel_err_median'])}, refined "
            f"{num(et['refined_autolabel']['rel_err_median'])} (n = {et['autolabel']['n']}).</p>"
        )
    body += seeds_table(al)
    if labels is not None:
        body += f"<p class='note'>{esc(labels.get('note', ''))}; depth source: {esc(labels.get('depth_source'))}.</p>"
    return body


def seeds_table(al: dict) -> str:
    """The retrain gain per detector seed (refined minus raw auto-labels), overall and per sub-dataset."""
    g, seeds = al.get("retrain_gain"), al.get("seeds")
    if not g or not seeds:
        return ""
    datasets = list(g["per_dataset"])
    rows = [
        [esc(k), num(v["autolabel"]["overall"]), num(v["refined"]["overall"]), f"{g['per_seed'][k]:+.2f}"]
        + [f"{g['per_dataset'][d][k]:+.2f}" for d in datasets]
        for k, v in seeds.items()
    ]
    verdict = "every seed gains" if g["every_seed_positive"] else "NOT every seed gains"
    sd = "" if g["sd"] is None else f" ± {g['sd']:.2f} (sd)"
    return (
        "<h3>Retrain gain per detector seed</h3>"
        + table(["seed", "AP3D auto-labels", "AP3D refined", "gain"] + [f"gain {esc(d)}" for d in datasets], rows)
        + f"<p>Mean gain {g['mean']:+.2f}{sd} over {len(seeds)} seeds (min {g['min']:+.2f}, max {g['max']:+.2f}): "
        f"{verdict}; every seed ≥ 0 on every sub-dataset: "
        f"{'yes' if g['every_seed_every_dataset_non_negative'] else 'no'}.</p>"
    )


def oracle_section(orc: dict | None) -> str:
    if orc is None:
        return missing("metrics/oracle.json")
    paper = orc["paper"]
    names = {
        "baseline": "baseline (the detector)",
        "oracle_dims": "oracle dimensions",
        "oracle_rotation": "oracle rotation",
        "oracle_dims_rotation": "oracle dims + rotation",
        "oracle_depth": "oracle depth (along the ray)",
        "oracle_all": "oracle dims + rotation + depth",
        "autolabel_depth": "auto-labeler depth (foundation depth)",
    }
    datasets = list(orc["rows"]["baseline"]["per_dataset"])
    rows = [
        [
            esc(names.get(k, k)),
            num(v["AP3D"]),
            num(v.get("delta"), True) if k != "baseline" else "",
            num(paper.get(k)) if k in paper else "–",
        ]
        + [num(v["per_dataset"][d]["AP3D"]) for d in datasets]
        for k, v in orc["rows"].items()
    ]
    return (
        f"<p>Each row replaces one attribute of the {orc['matched']} matched predictions (matching: "
        f"{esc(orc['matching'])}); scores are untouched. Paper column: Cube R-CNN on Omni3D.</p>"
        + table(["variant", "AP3D", "Δ", "paper AP3D"] + datasets, rows)
    )


def refine3d_section(r3: dict | None) -> str:
    if r3 is None:
        return missing("metrics/refine3d.json")
    from ..experiments.closed_set import stand_in_note

    splits = list(dict.fromkeys(s for v in r3.values() for s in v))
    rows = [
        [backend_label({"backend": b, "stand_in": stand_in_note(b)})]
        + [
            f"{num(v[s]['DirAcc'])} / {num(v[s]['FullAcc'])} / {num(v[s]['DepthErr'])}"
            f"<br><span class='note'>n {esc(v[s]['n'])}</span>"
            if s in v
            else "–"
            for s in splits
        ]
        for b, v in r3.items()
    ]
    return (
        "<p>The Refine3D benchmark (paper §5.1; perturbed GT boxes, 9 slots per object): DirAcc / FullAcc "
        "(first step, %) / DepthErr (after the loop, mean |d − d*| / s_obj) per split; n = scored samples "
        "(slow backends are scored on a seeded subset of objects, <code>refine3d.backend_max_objects</code>). "
        "The CNN rows are the STAND-IN for the VLM; a <code>vlm-tiny</code> row is the real VLM code path on a "
        "tiny random-init Qwen3-VL trained on CPU, not the paper's model. The non-visual scene backends "
        "(<code>scene-fusion</code>, <code>scene-regressor</code>, <code>gain-head</code>) are scored in scene rounds: "
        "every object of an image perturbed at once, each by one of its own draws, every box given the detector "
        "score <code>refine3d.scene_score</code>; they were calibrated on the detector's boxes (errors of about "
        "7 %), not on shifts of 10-150 % of the object's size.</p>"
        + table(["backend"] + splits, rows)
        + per_class_table(r3)
    )


def per_class_table(r3: dict, split: str = "kitti_real") -> str:
    """The real KITTI split per class (Car / Pedestrian / Cyclist / other): DirAcc / FullAcc, n."""
    classes = list(dict.fromkeys(c for v in r3.values() for c in (v.get(split) or {}).get("per_class", {})))
    if not classes:
        return ""
    rows = [
        [esc(b)]
        + [
            f"{num(pc[c]['DirAcc'])} / {num(pc[c]['FullAcc'])}<br><span class='note'>n {esc(pc[c]['n'])}</span>"
            if c in pc
            else "–"
            for c in classes
        ]
        for b, v in r3.items()
        for pc in [(v.get(split) or {}).get("per_class", {})]
        if pc
    ]
    return (
        f"<h3>{esc(split)} per class</h3><p>DirAcc / FullAcc of the real KITTI frames' perturbed GT, "
        "per KITTI class (van, truck, tram, misc and person sitting are 'other').</p>"
        + table(["backend"] + classes, rows)
    )


def gallery_section(plots_dir: Path) -> str:
    meta = plots_dir / "gallery" / "gallery.json"
    if not meta.is_file():
        return missing("plots/gallery/gallery.json")
    items = json.loads(meta.read_text())
    figs = []
    for it in items:
        path = plots_dir / "gallery" / it["file"]
        if not path.is_file():
            continue
        tokens = " → ".join(it["tokens"]) or "(no call)"
        figs.append(
            f"<figure>{img(path.read_bytes(), it['file'], '')}<figcaption><b>{esc(it['category'])}</b> "
            f"[{esc(it['backend'])}]<br><code>{esc(tokens)}</code><br>depth {it['depth_in']:.2f} → "
            f"{it['depth_out']:.2f} m (GT {it['depth_gt']:.2f})</figcaption></figure>"
        )
    return (
        "<p>Object crops with the detector's box in <span style='color:#d00'>red</span> and the refined box in "
        "<span style='color:#080'>green</span>, the emitted tokens per call, and the depths.</p>"
        f"<div class='gallery'>{''.join(figs)}</div>"
    )


def provenance_section(cs: dict | None, cv: dict | None, al: dict | None) -> str:
    seen = {}
    for b in list((cs or {}).get("backends", {}).values()) + list((cv or {}).get("backends", {}).values()):
        seen[b["backend"]] = b.get("stand_in", "")
    if al:
        seen[al["refine_backend"]["backend"]] = al["refine_backend"].get("stand_in", "")
    rows = [[f"<b>{esc(k)}</b>", esc(v or "the method's model")] for k, v in seen.items()]
    return (
        "<p>Which backend produced each number. Stand-ins are labelled in every table; the embedded data is the "
        "synthetic Omni3D-format benchmark (docs/synthetic.md), not the paper's datasets.</p>"
        + table(["backend", "what it is"], rows, 2)
    )


def summary_section(lines: list[str]) -> str:
    return "<ul>" + "".join(f"<li>{esc(l)}</li>" for l in lines) + "</ul>"


# ---------------------------------------------------------------- summary and the page


def ci_text(b: dict) -> str:
    ci = (b.get("delta_ci") or {}).get("overall")
    return f", 95% CI [{ci['lo']:+.2f}, {ci['hi']:+.2f}]" if ci and ci.get("lo") is not None else ""


def summary_lines(metrics_dir: str | Path) -> list[str]:
    """The headline numbers, one line each (also printed by `refineany3d report --summary`)."""
    m = Path(metrics_dir)
    cs, al, cv, orc = (load(m, f) for f in ("closed_set.json", "autolabel.json", "convergence.json", "oracle.json"))
    out = []
    ce = load(m, "ceilings.json")
    if ce:
        out.append("ceilings (test AP3D): " + ", ".join(f"{k} {v['AP3D']}" for k, v in ce["test"]["rows"].items()))
    if cs:
        out.append(
            f"closed-set AP3D: detector {cs['before']['overall']['AP3D']}; "
            + "; ".join(
                f"{b['backend']} {b['after']['overall']['AP3D']} ({b['delta']['AP3D']:+.2f}{ci_text(b)})"
                for b in cs["backends"].values()
            )
        )
        out += [
            f"shift ({b['backend']}): DirAcc depth-only {b['shift']['depth_only_gt_boxes']['DirAcc']} "
            "vs detector boxes "
            f"{b['shift']['detector_boxes']['DirAcc']}"
            for b in cs["backends"].values()
        ]
    if cv:
        out += [
            f"convergence ({b['backend']}): "
            + " ".join(f"K{c['K']}={c['AP3D']}" for c in b["curve"])
            + f"; exits 1st/2nd/cap {b['self_termination']['exit_1st_call_pct']}/"
            f"{b['self_termination']['exit_2nd_call_pct']}/{b['self_termination']['cap_pct']} %, "
            f"{b['self_termination']['mean_calls']} calls"
            for b in cv["backends"].values()
        ]
    if al:
        out.append(
            "auto-label retrain AP3D: "
            + ", ".join(f"{k} {v['ap3d']['overall']['AP3D']}" for k, v in al["detectors"].items())
        )
    if orc:
        out.append("oracle AP3D: " + ", ".join(f"{k} {v['AP3D']}" for k, v in orc["rows"].items()))
    return out or ["no experiment metrics found in " + str(m)]


def build_report(
    metrics_dir: str | Path, plots_dir: str | Path, out: str | Path, title: str, max_categories: int = 30
) -> Path:
    """Write the self-contained HTML report; returns its path."""
    m, p = Path(metrics_dir), Path(plots_dir)
    cs, al, cv, orc = (load(m, f) for f in ("closed_set.json", "autolabel.json", "convergence.json", "oracle.json"))
    parts = {
        "summary": ("Headline numbers", summary_section(summary_lines(m))),
        "provenance": ("Which backend produced each number", provenance_section(cs, cv, al)),
        "detector": ("The upstream detector", detector_section(load(m, "detector.json"))),
        "ceilings": (
            "Ceilings: what depth-only refinement could reach",
            ceilings_section(load(m, "ceilings.json"), load(m, "fusion.json")),
        ),
        "closed-set": (
            "(a) Closed-set: refining the detector",
            closed_set_section(
                ranked_closed_set(
                    cs,
                    *detbox_rows(load(m, "detbox_eval.json")),
                    *detbox_rows(load(m, "scenecnn_eval.json")),
                    *visual_head_rows(load(m, "visual_head_eval.json")),
                    lead=best_val_backend(m),
                ),
                protocol_notes(cs, m),
            ),
        ),
        "shift": (
            "The shift: depth-only vs coupled errors",
            shift_section(cs, load(m, "coupled.json"), load(m, "gate.json")),
        ),
        "depth-error": ("Depth error vs distance", depth_error_section(cs)),
        "per-category": ("Per-category AP3D", per_category_section(cs, max_categories)),
        "convergence": ("(c) Convergence and self-termination", convergence_section(cv)),
        "autolabel": (
            "(b) Auto-labels: retraining the detector",
            autolabel_section(al, load(m, "autolabel_labels.json")),
        ),
        "refine": (
            "The refine stage: refined predictions, do no harm",
            refine_stage_section(load(m, "refine.json"), p / "refine_kitti"),
        ),
        "oracle": ("(d) Oracle study", oracle_section(orc)),
        "refine3d": ("Refine3D benchmark", refine3d_section(load_refine3d(m)[0])),
        "camaware": (
            "Camera-aware inputs: the decision CNN with the camera",
            camaware_section(
                load(m, "camaware.json"),
                load(m, "refine3d.json"),
                cs,
                load(m, "detbox.json"),
                load(m, "detbox_eval.json"),
                load(m, "detbox_seeds.json"),
                load(m, "scenecnn.json"),
                load(m, "scenecnn_eval.json"),
                load(m, "scene_samples.json"),
                load(m, "scenecnn_seeds.json"),
                load(m, "scenecnn_seed_gates.json"),
            ),
        ),
        "real-training": (
            "Training on real annotations: mixed vs synthetic-only",
            real_training_section(load(m, "real_training.json"), load(m, "heldout.json")),
        ),
        "vlm": (
            "The tiny VLM: recipe, CoT, ablations",
            vlm_section(load(m, "vlm_stage2.json"), load(m, "vlm_ablation.json"), load(m, "vlm_stage2_cot.json")),
        ),
        "gallery": ("Gallery: before / after", gallery_section(p)),
    }
    nav = " · ".join(f'<a href="#{sid}">{esc(parts[sid][0])}</a>' for sid in SECTIONS)
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = "".join(section(sid, *parts[sid]) for sid in SECTIONS)
    page = (
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{esc(title)}</title>"
        f"<style>{CSS}</style></head><body><h1>{esc(title)}</h1><p class='note'>Generated {stamp} from "
        f"<code>{esc(m)}</code> and <code>{esc(p)}</code>.</p><nav>{nav}</nav>{body}</body></html>"
    )
    return atomic_write_text(out, page)


__all__ = ["SECTIONS", "build_report", "summary_lines"]

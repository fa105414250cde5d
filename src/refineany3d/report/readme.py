"""The README's results block, generated from the committed metrics files, so that the numbers the
README shows are the numbers `dvc repro` wrote (issue 16: results live in the repository).

    python -m refineany3d.report.readme [--metrics metrics] [--readme README.md] [--check]

It rewrites the text between `<!-- results:start -->` and `<!-- results:end -->` in the README
(or, with --check, exits 1 when that text is not what the metrics give; tests/test_readme.py
runs the check). Reads metrics/closed_set.json, ceilings.json, refine3d.json, autolabel.json,
refine.json and benchmarks' bench_refine.json / bench_memory.json / vlm_probe.json when present; a missing file is
a line that says so, never an old number.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from .html import best_val_backend, load_refine3d, ranked_closed_set, visual_head_rows
from .vlm import trained_cot_share

START, END = "<!-- results:start -->", "<!-- results:end -->"


def load(folder: Path, name: str) -> dict | None:
    path = folder / name
    return json.loads(path.read_text()) if path.is_file() else None


def signed(x: float | None) -> str:
    return "n/a" if x is None else f"{x:+.2f}"


def ci_text(ci: dict | None) -> str:
    return "" if not ci or ci.get("lo") is None else f" [{ci['lo']:+.2f}, {ci['hi']:+.2f}]"


def closed_set_lines(cs: dict | None) -> list[str]:
    if cs is None:
        return ["* Closed set: metrics/closed_set.json is missing (run `make repro`)."]
    before = cs["before"]["overall"]["AP3D"]
    rows = [
        "| backend | test AP3D | ΔAP3D [95 % CI] | "
        + " | ".join(f"Δ {d}" for d in cs["before"]["per_dataset"])
        + " | median rel. depth err | IoU up / down % |",
        "|---|---|---|" + "---|" * len(cs["before"]["per_dataset"]) + "---|---|",
        f"| the detector | {before} | | "
        + " | ".join("" for _ in cs["before"]["per_dataset"])
        + f" | {cs['depth_before']['rel_err_median']} | |",
    ]
    for b in cs["backends"].values():
        ci = b.get("delta_ci", {})
        per = [f"{signed(v)}{ci_text(ci.get(d))}" for d, v in b["delta"]["per_dataset"].items()]
        iou = b.get("iou_change", {})
        rows.append(
            f"| {b['backend']}{stale_mark(b, before)} | {b['after']['overall']['AP3D']} | {signed(b['delta']['AP3D'])}"
            f"{ci_text(ci.get('overall'))} | "
            + " | ".join(per)
            + f" | {b['depth_after']['rel_err_median']}"
            + f" | {iou.get('improved_pct', 'n/a')} / {iou.get('worsened_pct', 'n/a')} |"
        )
    note = stale_note(cs)
    return (
        [
            f"Refining the project's detector (closed set, `metrics/closed_set.json` and stage evaluate_detbox's row; "
            "best first; paired image-bootstrap "
            f"95 % CIs, {next(iter(cs['backends'].values())).get('delta_ci', {}).get('n_boot', '?')} resamples):",
            "",
        ]
        + rows
        + (["", note] if note else [])
    )


def stale_note(cs: dict) -> str:
    """The footnote of the rows stale_mark marks ('' when none): which detectors they were scored against."""
    before = cs["before"]["overall"]["AP3D"]
    others = sorted({own_detector(b) for b in cs["backends"].values() if stale_mark(b, before)})
    if not others:
        return ""
    return (
        "(†) scored by a stage not re-run since the detector was (its detector's test AP3D: "
        + ", ".join(str(x) for x in others)
        + f", not {before}): its Δ is against that detector, its AP3D not comparable with the rows above it."
    )


def stale_mark(row: dict, before: float) -> str:
    """' (†)' when a closed-set row was scored against another detector than the table's (a stage
    not re-run since the detector was), else ''."""
    own = own_detector(row)
    return " (†)" if own is not None and abs(own - before) > 0.01 else ""


def own_detector(row: dict) -> float | None:
    """The test AP3D of the detector a closed-set row was scored against (after - delta)."""
    try:
        return round(float(row["after"]["overall"]["AP3D"]) - float(row["delta"]["AP3D"]), 2)
    except (KeyError, TypeError, ValueError):
        return None


GAIN_HEAD_SPEC = re.compile(r"^gainhead:models/gain_head(?:_cf(\d+))?/(plans_)?seed(\d+)\.json$")
GAIN_HEADS = {False: "Gain head", True: "Gain head with scene plans"}  # the two heads of train_gain_head


def seed_grid(cs: dict | None, plans: bool = False) -> dict[tuple[int, int], dict]:
    """(cross-fitting seed, model seed) -> the gain head's closed-set row (crossfit seed 0 = models/gain_head);
    `plans`: the head that scores scene plans (plans_seed<s>.json) instead of the steps-only one."""
    out = {}
    for spec, b in (cs or {}).get("backends", {}).items():
        m = GAIN_HEAD_SPEC.match(spec)
        if m and bool(m.group(2)) == plans:
            out[(int(m.group(1) or 0), int(m.group(3)))] = b
    return out


def seed_grid_lines(cs: dict | None) -> list[str]:
    """The protocol's seed rule, per head: a gain counts only if every (cross-fitting, model) seed
    gains on every sub-dataset."""
    return [line for plans in GAIN_HEADS for line in head_grid_lines(seed_grid(cs, plans), GAIN_HEADS[plans])]


def head_grid_lines(grid: dict[tuple[int, int], dict], what: str) -> list[str]:
    if len(grid) < 2:
        return []
    overall = np.array([b["delta"]["AP3D"] for b in grid.values()])
    per = {
        d: [b["delta"]["per_dataset"][d] for b in grid.values()]
        for d in next(iter(grid.values()))["delta"]["per_dataset"]
    }
    counts = "; ".join(
        f"{d} {sum(v > 0 for v in vs)} up / {sum(v == 0 for v in vs)} never moved / {sum(v < 0 for v in vs)} down"
        for d, vs in per.items()
    )
    cells = ", ".join(f"cf{c}/s{m} {signed(grid[(c, m)]['delta']['AP3D'])}" for c, m in sorted(grid))
    return [
        f"* {what} over {len({c for c, _ in grid})} cross-fitting x {len({m for _, m in grid})} model seeds "
        f"(closed set): ΔAP3D mean {signed(float(overall.mean()))}, sd {overall.std(ddof=1):.2f}, min "
        f"{signed(float(overall.min()))} ({cells}); per sub-dataset: {counts}."
    ]


def ceilings_lines(c: dict | None) -> list[str]:
    if c is None:
        return ["* Ceilings: metrics/ceilings.json is missing."]
    names = {
        "a_gt_depth_on_ray": "GT depth on each box's own ray",
        "b_perfect_visual_judge": "a perfect visual judge",
        "c_shrunk_visual_judge": f"its move shrunk by w = {c['test'].get('w', 'n/a')}",
        "d_scene_fusion": "scene fusion",
        "d_scene_fusion_oracle_plane": "scene fusion with an oracle plane",
    }
    r = c["test"]["rows"]
    parts = [f"{names[k]} {r[k]['AP3D']}" for k in names if k in r]
    return (
        [
            f"* Ceilings (test AP3D, `metrics/ceilings.json`; the detector {r['detector']['AP3D']}): "
            + "; ".join(parts)
            + "."
        ]
        + yaw_lines(c["test"].get("errors") or {})
        + information_lines(c.get("input_information"))
    )


def yaw_lines(errors: dict) -> list[str]:
    """The detector's yaw error, raw and with the cuboid's symmetries removed (issue 12)."""
    rows = {n: e for n, e in errors.items() if "yaw_err_median_box_deg" in e}
    if not rows:
        return []
    parts = [
        f"{n} {e['yaw_err_median_deg']} -> {e['yaw_err_median_box_deg']} ({e['yaw_over_30deg_real_pct']} % of boxes "
        f"off by > 30 degrees for real, {e['yaw_over_30deg_symmetric_pct']} % only by symmetry)"
        for n, e in rows.items()
    ]
    return [
        "* The detector's yaw error (test, median degrees, raw -> the box's own: a 180-degree flip, or 90 with w and "
        "l swapped, is the same box): " + "; ".join(parts) + "."
    ]


def information_lines(info: dict | None) -> list[str]:
    """What the candidate CNN inputs explain of the detector's depth error (out-of-sample R^2)."""
    rows = {n: v for n, v in (info or {}).items() if isinstance(v, dict)}
    if not rows:
        return []
    cell = lambda v, k: f"{v[k]['r2_test']:.2f}"  # noqa: E731
    parts = [
        f"{n} category {cell(v, 'category')}, log(dims / prior) {cell(v, 'dims_prior')}, "
        f"both {cell(v, 'category+dims')}, 2D box vs projection {cell(v, 'box2d')}, "
        f"scene fusion's move {cell(v, 'scene')}"
        for n, v in rows.items()
    ]
    head = "* Depth error explained by each candidate input (linear, fitted on val, test R²): "
    return [head + "; ".join(parts) + "."]


def refine3d_lines(r: dict | None, conf: dict | None = None) -> list[str]:
    """One line per backend; a capped backend says its objects and n, a skipped spec says why
    (refine3d_confusion.json's `max_objects` and `skipped_backends`)."""
    if r is None:
        return ["* Refine3D: metrics/refine3d.json is missing."]
    detail = (conf or {}).get("backends", {})
    out = [
        "* Refine3D (perturbed GT, DirAcc / FullAcc / DepthErr, `metrics/refine3d.json`; the CoT twin: "
        "`refine3d_cot.json`):"
    ]
    for backend, splits in r.items():
        if not isinstance(splits, dict) or "standard" not in splits:
            continue
        scored = {s: v for s, v in splits.items() if isinstance(v, dict) and "DirAcc" in v}
        cells = [f"{s} {v['DirAcc']} / {v['FullAcc']} / {v['DepthErr']}" for s, v in scored.items()]
        caps = [d.get("max_objects") for d in detail.get(backend, {}).values() if d.get("max_objects")]
        ns = " / ".join(str(v["n"]) for v in scored.values())
        cap = f" (at most {max(caps)} objects a split: n {ns})" if caps else ""
        score = [d.get("scene_score") for d in detail.get(backend, {}).values() if d.get("scene_rounds")]
        scene = f" (scene rounds: every object of an image perturbed at once, score {score[0]})" if score else ""
        out.append(f"  {backend}: " + "; ".join(cells) + cap + scene + ".")
    skipped = (conf or {}).get("skipped_backends") or []
    if skipped:
        out.append("  Not scored: " + "; ".join(skipped) + ".")
    return out


def autolabel_lines(al: dict | None) -> list[str]:
    if al is None:
        return ["* Auto-labels: metrics/autolabel.json is missing."]
    q, e = al["label_quality_test"], al.get("label_depth_error_test") or {}
    line = (
        f"* Auto-labels refined by {al['refine_backend']['backend']}: test labels' AP3D "
        f"{q['autolabel']['overall']['AP3D']} -> {q['refined_autolabel']['overall']['AP3D']}"
    )
    if e:
        before, after = e["autolabel"]["rel_err_median"], e["refined_autolabel"]["rel_err_median"]
        line += f", median rel. depth error {before} -> {after}"
    g = al.get("retrain_gain")
    if g:
        sd = "" if g["sd"] is None else f" ± {g['sd']:.2f}"
        line += (
            f"; the detector retrained on them gains {g['mean']:+.2f}{sd} AP3D over the raw auto-labels "
            f"(seeds: "
            + ", ".join(f"{k} {v:+.2f}" for k, v in g["per_seed"].items())
            + f"; every seed positive: {'yes' if g['every_seed_positive'] else 'no'})"
        )
    return [line + "."]


def do_no_harm_lines(rf: dict | None) -> list[str]:
    """The refine stage's check on real KITTI LiDAR boxes: first-call <depth_ok> share per backend."""
    if rf is None:
        return ["* Do no harm: metrics/refine.json is missing."]
    cells = [
        f"{v['backend']} {v['first_ok_pct']} % ({name}, n {v['objects']})"
        for name, row in rf["kitti"].items()
        for v in row.values()
    ]
    return [
        f"* Do no harm (stage refine, `metrics/refine.json`): share of Point-GNN LiDAR boxes on real KITTI frames "
        f"left alone (`<depth_ok>` at the first call; target {rf['do_no_harm_target_pct']} %): "
        + "; ".join(cells)
        + "."
    ]


def bench_lines(br: dict | None, bm: dict | None) -> list[str]:
    out = []
    if br:
        old = lambda v: "†" if br.get("run") and v.get("run") != br["run"] else ""  # noqa: E731
        cells = [
            f"{k}{old(v)} {v['loop_ms']} ms ({v.get('loop_cpu_ms', 'n/a')} ms CPU)" for k, v in br["backends"].items()
        ]
        earlier = any(old(v) for v in br["backends"].values())
        out.append(
            f"* Whole refinement loop per object, wall (CPU time of all threads) (`benchmarks/refine.py`, "
            f"{br['threads']} threads, load {br.get('load_avg_1m')} on {br.get('cpu_count')} cores): "
            + "; ".join(cells)
            + "."
            + (" † = measured by an earlier run (`--update` kept its row; its load differed)." if earlier else "")
        )
    if bm:
        out.append(
            f"* Peak memory, {bm['boxes_in_one_image']} boxes in one image (`benchmarks/memory.py`): "
            f"worst {bm['worst_peak_rss_mb']} MB (target {bm['target_mb']} MB)."
        )
    return out


def vlm_lines(s2: dict | None, ab: dict | None, s2cot: dict | None = None) -> list[str]:
    """The tiny VLM's recipe, val accuracy (with the CoT and its quality where it trains on one), the
    same for its CoT twin (stage train_stage2_cot); the ablation's orderings."""
    if s2 is None:
        return ["* Tiny VLM: metrics/vlm_stage2.json is missing."]
    twin = [model_line(s2cot, "Its CoT twin", "vlm_stage2_cot.json")] if s2cot else []
    return [model_line(s2, "Tiny VLM", "vlm_stage2.json")] + twin + ablation_lines(ab)


def model_line(s2: dict, what: str, name: str) -> str:
    recipe = s2.get("recipe") or "unrecorded"
    lr = f" at lr {s2['lr']}" if s2.get("lr") else ""
    head = f"* {what} ({recipe} recipe, {s2.get('steps')} stage-2 steps{lr}, `metrics/{name}`)"
    if trained_cot_share(s2) <= 0:
        ev = (s2.get("eval") or {}).get("without_cot") or {}
        return (
            f"{head}, trained on the bare Action line (no CoT): val DirAcc / FullAcc "
            f"{pct(ev.get('dir_acc'))} / {pct(ev.get('full_acc'))} (n {ev.get('n')})."
        )
    ev = (s2.get("eval") or {}).get("with_cot") or {}
    q = ev.get("cot_quality") or {}
    return (
        f"{head}: val DirAcc / FullAcc with CoT {pct(ev.get('dir_acc'))} / {pct(ev.get('full_acc'))} "
        f"(n {ev.get('n')}); its CoT: {pct(q.get('distinct_sentence_share'))} % distinct sentences, "
        f"{pct(q.get('repetitive_share'))} % looping, {pct(q.get('validator_pass_rate'))} % pass the validator, "
        f"{pct(q.get('agreement_rate'))} % agree with the Action."
    )


def ablation_lines(ab: dict | None) -> list[str]:
    """The ablation's row range and the paper's orderings that hold on every seed."""
    out = []
    if ab:
        held = [o["claim"] for o in ab["orderings"] if o["holds_every_seed"]]
        dirs = [r["DirAcc"] for r in ab["rows"].values()]
        out.append(
            f"* Ablation at tiny scale (`metrics/vlm_ablation.json`, {ab['budget']['stage2_steps']} steps at lr "
            f"{ab['budget'].get('stage2_lr', 'not recorded')} x "
            f"seeds {ab['budget']['seeds']}, n {ab['budget']['val_samples']} val samples): the rows' DirAcc "
            f"{min(dirs)}-{max(dirs)} (chance 33.3); {len(held)} of the paper's {len(ab['orderings'])} orderings "
            f"hold on every seed" + (f" ({'; '.join(held)})." if held else ".")
        )
    return out


def probe_lines(pr: dict | None) -> list[str]:
    """The VLM capacity probes (benchmarks/vlm_probe.py): val direction accuracy per configuration."""
    if not pr or not pr.get("runs"):
        return []

    def refine3d(r: dict) -> str:
        cells = [f"{split} {v['DirAcc']} / {v['FullAcc']}" for split, v in (r.get("refine3d") or {}).items()]
        return f" (Refine3D DirAcc / FullAcc: {', '.join(cells)})" if cells else ""

    def cell(name: str, r: dict) -> str:
        if "subset" not in r:  # a model folder trained elsewhere, scored on Refine3D only
            return f"{name} ({r['model']}, {r.get('steps')} steps, seed {r.get('seed')}){refine3d(r)}"
        mix, lr = "", f", lr {r['lr']:g}" if r.get("lr") else ""
        if r.get("cot_share"):
            w = r.get("with_cot") or {}
            mix = f", CoT on {100 * r['cot_share']:.0f} % of the samples (decoded with it: {w.get('dir_acc')})"
        return (
            f"{r['subset']} (chance {r['chance_pct']}), vision {r['vision_depth']} x {r['vision_hidden']}, "
            f"{r['side']} px, {r['steps']} steps{mix}{lr}, seed {r.get('seed', 0)}: {r['dir_acc']}{refine3d(r)}"
        )

    cells = [cell(name, r) for name, r in pr["runs"].items()]
    head = "* Tiny VLM probes (`benchmarks/vlm_probe.py`, val DirAcc %, decoded without the CoT): "
    return [head + "; ".join(cells) + "."]


def real_training_lines(rt: dict | None) -> list[str]:
    """The synthetic-only, mixed (synthetic + real annotations) and sim-to-real variant decision
    models on held-out real frames, each twin against the synthetic-only one."""
    if rt is None:
        return ["* Training on real annotations: metrics/real_training.json is missing."]
    s, b = rt["summary"], rt["budget"]

    def mean(twin: str, split: str) -> float:
        return s[twin][split]["DirAcc"]["mean"]

    def cis(twin: str) -> str:
        per = rt["paired_minus_synthetic_DirAcc"][twin]
        return ", ".join(
            f"seed {k} {signed(c['delta'])} [{signed(c['lo'])}, {signed(c['hi'])}]"
            for k, c in ((k, v["real_test"]) for k, v in per.items())
        )

    refs = ", ".join(
        f"{name} {r['real_test']['DirAcc']} / {r['real_test']['FullAcc']}"
        for name, r in rt["rows"].items()
        if "_seed" not in name
    )
    twins = "; ".join(
        f"{t} {mean(t, 'real_test')} (vs synthetic: {cis(t)}; {rt['verdicts'][t]}; Standard {mean(t, 'standard')})"
        for t in rt["verdicts"]
    )
    n = rt["accounting"]["real_test"]["objects"]
    return [
        f"* Training on real annotations (`metrics/real_training.json`, CNN stand-in twins, {b['epochs']} x "
        f"{b['samples_per_epoch']} samples, {100 * b['real_share']:.0f} % real in the mixed one): held-out real "
        f"frames ({n} objects), DirAcc mean over seeds: synthetic-only {mean('synthetic', 'real_test')} (Standard "
        f"{mean('synthetic', 'standard')}); {twins}. References on the same real samples (DirAcc / FullAcc): {refs}."
    ]


def twin_splits_lines(ts: dict | None) -> list[str]:
    """The train_real twins on the other synthetic splits, each against its seed's synthetic twin."""
    if ts is None:
        return [
            "* The real-training twins on the other synthetic splits: metrics/real_training_synthetic.json is missing."
        ]
    parts = []
    for twin, per_seed in ts["paired_minus_synthetic_DirAcc"].items():
        for sp in next(iter(per_seed.values()), {}):
            ds = ", ".join(
                f"{signed(v[sp]['delta'])} [{signed(v[sp]['lo'])}, {signed(v[sp]['hi'])}]" for v in per_seed.values()
            )
            parts.append(f"{twin} {sp} {ds}")
    n = {sp: a.get("scored_objects", a["objects"]) for sp, a in ts["accounting"].items()}
    return [
        f"* The same twins on the other synthetic splits (`metrics/real_training_synthetic.json`, objects {n}; "
        f"DirAcc minus the synthetic twin, per seed): {'; '.join(parts)}."
    ]


def heldout_lines(ho: dict | None) -> list[str]:
    """The held-out real check: every backend on the nuScenes frames, scored once."""
    if ho is None:
        return ["* Held-out real check: metrics/heldout.json is missing."]
    rows = ho["rows"]["nuscenes"]
    cells = ", ".join(f"{Path(k).name} {v['DirAcc']} / {v['FullAcc']}" for k, v in rows.items())
    return [
        f"* Held-out real check (`metrics/heldout.json`, nuScenes, {ho['accounting']['objects']} objects, scored once, "
        f"never tuned on; DirAcc / FullAcc): {cells}. nuScenes has no hand-drawn 2D boxes, so geometric fitting is "
        "handed the GT box's own projection here: an oracle, not a comparison."
    ]


def camaware_lines(cam: dict | None) -> list[str]:
    if cam is None:
        return ["* Camera-aware CNN: metrics/camaware.json is missing."]
    b, t = cam["train"]["best"], cam.get("image_only_twin") or {}
    twin = f" vs its image-only twin {t['DirAcc']} / {t['FullAcc']}" if t else ""
    return [
        "* Camera-aware decision CNN (stand-in; ray channels, angular size, log(d / s_obj); `metrics/camaware.json`, "
        f"one seed): val DirAcc / FullAcc {b['DirAcc']} / {b['FullAcc']}{twin} on the same objects; its Refine3D "
        "and closed-set rows are `decision-cnn-onnx-camaware` above."
    ]


def detbox_rows(ev: dict | None) -> tuple[dict | None, dict | None]:
    """evaluate_detbox's closed-set rows: the model, and the model behind its per-sub-dataset gate."""
    return (ev or {}).get("closed_set"), (ev or {}).get("closed_set_gated")


def tau_text(gate: dict | None) -> str:
    """'name tau, ...' of a per-dataset gate: the gate record, or a calibrate_gate metrics file
    ({model: record}) of one model."""
    gate = gate or {}
    if "tau_by_dataset" not in gate and len(gate) == 1:
        gate = next(iter(gate.values())) or {}
    return ", ".join(f"{k} {v:.2f}" for k, v in (gate.get("tau_by_dataset") or {}).items())


def gated_text(g: dict | None, gate: dict | None) -> str:
    if g is None:
        return ""
    taus = tau_text(gate)
    return (
        f"; behind its val gate (one tau per sub-dataset, `metrics/gate_detbox.json`: {taus or '?'}; 1.01 = never "
        f"move) {signed(g['delta']['AP3D'])}{ci_text((g.get('delta_ci') or {}).get('overall'))}"
    )


def seeds_text(sd: dict | None, source: str = "detbox_seeds.json", seed0: float | None = None) -> str:
    """A model's seeds (metrics/detbox_seeds.json, scenecnn_seeds.json): each seed's ΔAP3D, mean, sd, signs.
    `seed0`: the ΔAP3D of seed 0's own stage (its evaluate row), which the seeds file copies; when the
    two differ the seeds stage was not re-run since, and the text says so (†)."""
    if not sd:
        return ""
    s = sd["summary"]
    cells = ", ".join(f"seed {k} {signed(v['delta']['AP3D'])}" for k, v in sd["closed_set"].items())
    per = "; ".join(
        f"{n} {c['up']} up / {c['zero']} never moved / {c['down']} down" for n, c in s["per_dataset"].items()
    )
    return (
        f" Over {len(s['seeds'])} decision-model seeds (`metrics/{source}`, closed set): {cells}; mean "
        f"{signed(s['mean'])}, sd {s['sd']}; per sub-dataset: {per}.{stale_seeds_text(sd, seed0)}"
    )


def stale_seeds_text(sd: dict, seed0: float | None) -> str:
    """' (†) ...' when a seeds file's seed 0 is not its own stage's row any more, else ''."""
    own = (sd["closed_set"].get("0") or {}).get("delta", {}).get("AP3D")
    if seed0 is None or own is None or abs(float(own) - float(seed0)) <= 0.005:
        return ""
    return (
        f" (†) Not re-run since seed 0's stage was: its seed 0 ({signed(own)}) is not that stage's row "
        f"({signed(seed0)}), so these seeds were scored against an earlier detector or model."
    )


def eval_delta(ev: dict | None, key: str = "closed_set") -> float | None:
    """The overall ΔAP3D of an evaluate stage's closed-set row (`closed_set` or `closed_set_gated`)."""
    try:
        return float(ev[key]["delta"]["AP3D"])
    except (KeyError, TypeError, ValueError):
        return None


def refine3d_text(splits: dict) -> str:
    """'split DirAcc / FullAcc, ...' of a Refine3D record's splits."""
    return ", ".join(f"{s} {v['DirAcc']} / {v['FullAcc']}" for s, v in splits.items())


def detbox_lines(det: dict | None, ev: dict | None, gate: dict | None = None, seeds: dict | None = None) -> list[str]:
    """The detector-box-trained model (issue 12, item 2): its closed set, DirAcc on detector boxes, Refine3D."""
    if det is None or ev is None:
        return ["* Trained on the detector's boxes: metrics/detbox.json or detbox_eval.json is missing."]
    cs, splits = ev["closed_set"], ev["refine3d"]["splits"]
    ci_s = ci_text((cs.get("delta_ci") or {}).get("overall"))
    sh, ba = ((cs.get("shift") or {}).get(k) or {} for k in ("detector_boxes", "detector_boxes_best_action"))
    r3 = refine3d_text(splits)
    b = det["train"]["best"]
    return [
        f"* Trained on the detector's own boxes (stand-in CNN, camera-aware recipe + {det['detbox_rows']} "
        f"cross-fitted detector-box rows at share {det['share']}, IoU-gain labels; `metrics/detbox.json`, "
        f"`detbox_eval.json`, seed 0, test scored once): closed-set ΔAP3D {signed(cs['delta']['AP3D'])}{ci_s}"
        f"{gated_text(ev.get('closed_set_gated'), gate)}, "
        f"DirAcc / FullAcc on detector boxes {sh.get('DirAcc', '–')} / {sh.get('FullAcc', '–')} (best-action labels "
        f"{ba.get('DirAcc', '–')} / {ba.get('FullAcc', '–')}); Refine3D "
        f"DirAcc / FullAcc {r3}; val {b['DirAcc']} / {b['FullAcc']}.{seeds_text(seeds, seed0=eval_delta(ev))}"
    ]


def scenecnn_lines(
    sc: dict | None,
    ev: dict | None,
    gate: dict | None = None,
    seeds: dict | None = None,
    seed_gates: dict | None = None,
) -> list[str]:
    """The scene-aware model (issue 12, item 4): its closed set (and gated row), Refine3D, val, seeds."""
    if sc is None or ev is None:
        return ["* With scene inputs: metrics/scenecnn.json or scenecnn_eval.json is missing."]
    cs, splits = ev["closed_set"], ev["refine3d"]["splits"]
    ci_s = ci_text((cs.get("delta_ci") or {}).get("overall"))
    g = ev.get("closed_set_gated")
    taus = tau_text(gate)
    gated = (
        f"; behind its val gate (`metrics/gate_scenecnn.json`: {taus or '?'}) {signed(g['delta']['AP3D'])}"
        f"{ci_text((g.get('delta_ci') or {}).get('overall'))}"
        if g
        else ""
    )
    per = ", ".join(f"{k} {signed(v)}" for k, v in cs["delta"].get("per_dataset", {}).items())
    r3 = refine3d_text(splits)
    return [
        f"* With scene inputs too (the same detector-box recipe + the scene fusion's opinions as numbers; "
        f"`metrics/scenecnn.json`, `scenecnn_eval.json`, seed 0, test scored once): closed-set ΔAP3D "
        f"{signed(cs['delta']['AP3D'])}{ci_s} ({per}){gated}; Refine3D DirAcc / FullAcc {r3}; "
        f"val {sc['train']['best']['DirAcc']} / {sc['train']['best']['FullAcc']}."
        + seeds_text(seeds, "scenecnn_seeds.json", eval_delta(ev))
        + (
            " Each seed behind its own val gate:"
            + seeds_text(seed_gates, "scenecnn_seed_gates.json", eval_delta(ev, "closed_set_gated"))
            if seed_gates
            else ""
        )
    ]


VISUAL_HEAD_SPEC = re.compile(r"visual_head(?:_cf(\d+))?/(plans_)?seed(\d+)\.json$")
VISUAL_KINDS = {  # kind -> (model file stem, training record's seeds key, eval's Refine3D key, backend name)
    "steps": ("seed", "seeds", "refine3d", "gain-head-visual"),
    "plans": ("plans_seed", "plans_seeds", "refine3d_plans", "gain-head-visual-plans"),
}


def visual_head_label(spec: str) -> str:
    """'cf<c>/s<m>' of a visual gain head's spec (cross-fitting c; models/visual_head = cf0)."""
    m = VISUAL_HEAD_SPEC.search(spec)
    return f"cf{m.group(1) or 0}/s{m.group(3)}" if m else spec


def visual_kind(spec: str) -> str:
    """'plans' for a visual plan head's spec (plans_seed<s>.json), else 'steps'."""
    m = VISUAL_HEAD_SPEC.search(spec)
    return "plans" if m and m.group(2) else "steps"


def visual_head_lines(
    vh: dict | None, ev: dict | None, bench: dict | None = None, vh_cf1: dict | None = None
) -> list[str]:
    """The gain head that also reads the CNN's view of the crop, one line per kind (steps only; with
    visual_head.plans the plan head): every (cross-fitting, seed) model's closed set, val, Refine3D, cost."""
    if vh is None or ev is None:
        return ["* The visual gain head: metrics/visual_head.json or visual_head_eval.json is missing."]
    out = []
    for kind in VISUAL_KINDS:
        rows = {spec: r for spec, r in ev["closed_set"].items() if visual_kind(spec) == kind}
        if rows:
            out.append(visual_kind_line(kind, rows, vh, ev, bench, vh_cf1))
    return out


def visual_kind_line(kind: str, rows: dict, vh: dict, ev: dict, bench: dict | None, vh_cf1: dict | None) -> str:
    """One kind's line of visual_head_lines."""
    stem, seeds_key, r3d_key, backend = VISUAL_KINDS[kind]
    deltas = np.array([r["delta"]["AP3D"] for r in rows.values()])
    sd = float(deltas.std(ddof=1)) if len(deltas) > 1 else 0.0
    cells = ", ".join(
        f"{visual_head_label(spec)} {signed(r['delta']['AP3D'])}{ci_text((r.get('delta_ci') or {}).get('overall'))}"
        for spec, r in rows.items()
    )
    first = next(iter(rows.values()))
    per = {d: [r["delta"]["per_dataset"][d] for r in rows.values()] for d in first["delta"]["per_dataset"]}
    counts = "; ".join(
        f"{d} {sum(v > 0 for v in vs)} up / {sum(v == 0 for v in vs)} never moved / {sum(v < 0 for v in vs)} down"
        for d, vs in per.items()
    )
    val = "; ".join(
        f"cf{c} " + " / ".join(str(r["val_AP3D_visual_head"]["AP3D"]) for r in v.get(seeds_key, {}).values())
        for c, v in enumerate([vh, vh_cf1])
        if v and v.get(seeds_key)
    )
    tried = sum(
        v.get(seeds_key, {}).get(k, {}).get("configurations_tried", 0)
        for v in (vh, vh_cf1 or {})
        for k in v.get(seeds_key, {})
    )
    cost = ((bench or {}).get("backends") or {}).get(backend)
    cost_s = f"; loop {cost['loop_ms']} ms per object ({cost['loop_cpu_ms']} ms CPU)" if cost else ""
    r3d = (ev.get(r3d_key) or {}).get("splits")
    what = "the scene plans beside the 6 moves; " if kind == "plans" else ""
    return (
        f"* The gain head with the crop too{' and the scene plans' if kind == 'plans' else ''} "
        f"(`vgainhead:models/visual_head/{stem}<s>.json`, backend {backend}, stages train_visual_head / "
        f"evaluate_visual_head: the scene features, has_score and the CNN `{vh['cnn']}`'s 6 action probabilities; "
        f"{what}trained on the cross-fitted detector boxes and the train split's perturbed-GT slot samples; "
        f"{tried} margin configurations over {len(rows)} models, on val): closed-set "
        f"ΔAP3D {cells}; mean {signed(float(deltas.mean()))}, sd {sd:.2f}; "
        f"per sub-dataset: {counts}; {median_depth_text(rows.values())}; val AP3D (seeds in order) {val} "
        f"(detector {vh['val_AP3D_detector']['AP3D']}); Refine3D "
        f"(seed 0, boxes without a detector score) {refine3d_text(r3d) if r3d else 'not run'}{cost_s}."
    )


def median_depth_text(rows) -> str:
    """'median rel. depth error B -> lo..hi (down p..q %)' over closed-set rows (each with depth_before / after)."""
    rows = [r for r in rows if r.get("depth_before") and r.get("depth_after")]
    if not rows:
        return "median rel. depth error not recorded"
    before = rows[0]["depth_before"]["rel_err_median"]
    after = [r["depth_after"]["rel_err_median"] for r in rows]
    down = [100 * (1 - a / before) for a in after]
    return (
        f"median rel. depth error {before} -> {min(after)}..{max(after)} "
        f"(down {min(down):.1f}..{max(down):.1f} %, {sum(d >= 20 for d in down)} of {len(down)} models >= 20 %)"
    )


def pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def results_block(metrics: Path) -> str:
    lines = (
        closed_set_lines(
            ranked_closed_set(
                load(metrics, "closed_set.json"),
                *detbox_rows(load(metrics, "detbox_eval.json")),
                *detbox_rows(load(metrics, "scenecnn_eval.json")),
                *visual_head_rows(load(metrics, "visual_head_eval.json")),
                lead=best_val_backend(metrics),
            )
        )
        + [""]
        + seed_grid_lines(load(metrics, "closed_set.json"))
        + ceilings_lines(load(metrics, "ceilings.json"))
        + autolabel_lines(load(metrics, "autolabel.json"))
        + do_no_harm_lines(load(metrics, "refine.json"))
        + refine3d_lines(*load_refine3d(metrics))
        + camaware_lines(load(metrics, "camaware.json"))
        + detbox_lines(
            load(metrics, "detbox.json"),
            load(metrics, "detbox_eval.json"),
            load(metrics, "gate_detbox.json"),
            load(metrics, "detbox_seeds.json"),
        )
        + scenecnn_lines(
            load(metrics, "scenecnn.json"),
            load(metrics, "scenecnn_eval.json"),
            load(metrics, "gate_scenecnn.json"),
            load(metrics, "scenecnn_seeds.json"),
            load(metrics, "scenecnn_seed_gates.json"),
        )
        + visual_head_lines(
            load(metrics, "visual_head.json"),
            load(metrics, "visual_head_eval.json"),
            load(metrics, "bench_refine.json"),
            load(metrics, "visual_head_cf1.json"),
        )
        + real_training_lines(load(metrics, "real_training.json"))
        + twin_splits_lines(load(metrics, "real_training_synthetic.json"))
        + heldout_lines(load(metrics, "heldout.json"))
        + vlm_lines(
            load(metrics, "vlm_stage2.json"), load(metrics, "vlm_ablation.json"), load(metrics, "vlm_stage2_cot.json")
        )
        + probe_lines(load(metrics, "vlm_probe.json"))
        + bench_lines(load(metrics, "bench_refine.json"), load(metrics, "bench_memory.json"))
    )
    return "\n".join(lines)


def splice(readme: str, block: str) -> str:
    if START not in readme or END not in readme:
        raise ValueError(f"the README has no {START} ... {END} block")
    head, rest = readme.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{block}\n{END}{tail}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--metrics", type=Path, default=Path("metrics"))
    ap.add_argument("--readme", type=Path, default=Path("README.md"))
    ap.add_argument("--check", action="store_true", help="exit 1 when the README's block differs from the metrics")
    args = ap.parse_args()
    text = args.readme.read_text()
    new = splice(text, results_block(args.metrics))
    if args.check:
        if new != text:
            sys.exit(
                f"{args.readme}: the results block is not what {args.metrics}/ gives; run "
                "python -m refineany3d.report.readme"
            )
        return
    from ..io.atomic import atomic_write_text

    atomic_write_text(args.readme, new)
    print(f"readme: results block rewritten from {args.metrics}/")


if __name__ == "__main__":
    main()

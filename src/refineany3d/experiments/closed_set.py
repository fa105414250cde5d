"""Experiment (a), closed-set: the detector's test predictions -> refine -> AP3D before / after
(paper §5.2-5.3), for every configured backend; plus the shift study of paper App. A.2.

For each backend (ONNX decision model, the coupled-perturbation one, geometric fitting, the VLM
when present) it records
* AP3D (Omni3D protocol) overall, per sub-dataset, per group and per category, before / after,
  and KITTI AP (R40, strict and loose overlaps) of the street set via `convert to-kitti`;
* self-termination: the share of objects exiting at the 1st call / 2nd call / the cap, mean calls;
* depth error of the matched predictions before / after (median |d - d*| / d*, mean |d - d*| /
  s_obj, the share improved / worsened) and binned by GT distance (for the plot);
* the SHIFT: first-step DirAcc / FullAcc on the detector's own boxes, label = the direction to
  the GT depth (target_action((d - d*) / s_obj)), next to the same on depth-only errors: the GT
  box moved along its ray to the detector's depth (same depth error, GT dims / yaw / position),
  and the AP3D of those depth-only boxes before / after the same refinement. The gap is the
  distribution shift from depth-only training perturbations to coupled errors.
A gallery of before / after crops (red = input box, green = refined, with the emitted tokens) is
written for one backend. Output: metrics/closed_set.json, plots/experiments/*.csv, plots/gallery/.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from ..actions import ALL_ACTIONS, target_action
from ..eval.decisions import TOKEN_TO_ACTION, first_step_metrics
from ..io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from ..io.omni3d import annotation_box, prediction_box
from ..render import crop_of
from .common import TestSet, ap3d, evaluated_only, kitti_ap, matched_gt, refine_all, refined_predictions, with_box

DEPTH_BINS = {
    "SynthStreet": [0, 10, 20, 30, 45, 1e9],
    "SynthRoom": [0, 2, 3, 4, 5.5, 1e9],
    "SynthTabletop": [0, 0.45, 0.6, 0.75, 0.9, 1e9],
}
DEFAULT_BINS = [0, 2, 5, 10, 20, 40, 1e9]
STAND_INS = {
    "decision-cnn": "small CNN decision model: the CPU stand-in for the VLM",
    "geometric-fit": "non-learned baseline (paper App. A.1), given the GT tight 2D box",
    "vlm-tiny": "tiny random-init Qwen3-VL trained on CPU — not the paper's model",
    "always-ok": "trivial baseline: never moves a box",
    "random": "trivial baseline: random actions",
    "oracle": "reads the GT depth: a bookkeeping check, never a result",
    "scene-fusion": "non-visual: the detector's depth fused with the ground plane fitted from its own boxes",
}
GATE_NOTE = "; moves only when p(direction) >= tau, tau calibrated on the val split"


def stand_in_note(name: str) -> str:
    """What a backend is, for every table that shows its numbers ('' for the real VLM)."""
    gate = GATE_NOTE if "+gate" in name else ""
    for key, note in STAND_INS.items():
        if name.startswith(key):
            return note + gate
    return gate.lstrip("; ")


def display_name(spec: str, decider) -> str:
    """The backend's name, plus its model file when the spec names one (two CNN models share a
    Decider.name): 'decision-cnn-onnx (decision_coupled.onnx)'; a file in a model folder keeps
    the folder, so that seeds of two trainings differ: 'gain-head (gain_head_cf1/seed0.json)'."""
    from ..refine.backends import spec_model_path

    target = spec_model_path(spec)
    if len(target.parts) > 2 and target.suffix:
        return f"{decider.name} ({target.parent.name}/{target.name})"
    if len(target.parts) > 1 or target.suffix in (".onnx", ".pt"):
        return f"{decider.name} ({target.name})"
    return decider.name


def make_backends(specs: list[str], optional: list[str], threads: int) -> tuple[list[tuple[str, object]], list[dict]]:
    """(spec, decider) of every backend that can be built; the optional ones whose model is
    missing are returned as skipped with the reason (a missing required one raises)."""
    from ..refine.backends import make_decider

    out, skipped = [], []
    for spec in specs:
        try:
            out.append((spec, make_decider(spec, threads=threads)))
        except Exception as e:  # noqa: BLE001 - reported, and re-raised for required backends
            if spec not in optional:
                raise
            skipped.append({"spec": spec, "reason": f"{type(e).__name__}: {e}"})
    return out, skipped


def termination(results) -> dict:
    """Shares (%) exiting at the 1st / 2nd call (<depth_ok>) or running to the cap, mean calls."""
    n = max(len(results), 1)
    first = sum(r.exit_step == 1 for r in results)
    second = sum(r.exit_step == 2 for r in results)
    later = sum(r.exit_step > 2 for r in results)
    cap = sum(r.exit_step == 0 for r in results)
    return {
        "exit_1st_call_pct": round(100 * first / n, 1),
        "exit_2nd_call_pct": round(100 * second / n, 1),
        "exit_later_pct": round(100 * later / n, 1),
        "cap_pct": round(100 * cap / n, 1),
        "mean_calls": round(float(np.mean([r.n_calls for r in results])), 3) if results else 0.0,
        "n": len(results),
    }


def depth_stats(preds: list[dict], gts: list[dict | None], depths: np.ndarray) -> dict:
    """Errors of matched predictions at the given depths (N,)."""
    idx = [i for i, g in enumerate(gts) if g is not None]
    if not idx:
        return {"n": 0}
    z = np.array([annotation_box(gts[i]).depth for i in idx])
    d = depths[idx]
    s = np.array([prediction_box(preds[i]).s_obj for i in idx])
    return {
        "n": len(idx),
        "rel_err_median": round(float(np.median(np.abs(d - z) / z)), 4),
        "rel_err_mean": round(float(np.mean(np.abs(d - z) / z)), 4),
        "err_over_s_obj_mean": round(float(np.mean(np.abs(d - z) / s)), 4),
    }


def improvement(before: np.ndarray, after: np.ndarray, gts: list[dict | None]) -> dict:
    idx = [i for i, g in enumerate(gts) if g is not None]
    z = np.array([annotation_box(gts[i]).depth for i in idx])
    eb, ea = np.abs(before[idx] - z), np.abs(after[idx] - z)
    n = max(len(idx), 1)
    return {
        "improved_pct": round(100 * float(np.sum(ea < eb - 1e-9)) / n, 1),
        "worsened_pct": round(100 * float(np.sum(ea > eb + 1e-9)) / n, 1),
        "unchanged_pct": round(100 * float(np.sum(np.abs(ea - eb) <= 1e-9)) / n, 1),
    }


def binned_errors(test: TestSet, preds: list[dict], gts: list[dict | None], depths: np.ndarray) -> dict:
    """Median |d - d*| / d* per GT-distance bin, per sub-dataset: {name: [{lo, hi, n, err}]}
    (the median: a few gross failures would dominate a mean)."""
    out: dict[str, list[dict]] = {}
    for k in range(len(test.datasets)):
        name = test.name_of(k)
        bins = DEPTH_BINS.get(name, DEFAULT_BINS)
        idx = [i for i, g in enumerate(gts) if g is not None and test.owner[int(preds[i]["image_id"])] == k]
        z = np.array([annotation_box(gts[i]).depth for i in idx])
        e = np.abs(depths[idx] - z) / np.maximum(z, 1e-6) if idx else np.zeros(0)
        rows = []
        for lo, hi in zip(bins[:-1], bins[1:]):
            m = (z >= lo) & (z < hi)
            rows.append(
                {
                    "lo": lo,
                    "hi": hi if hi < 1e8 else None,
                    "n": int(m.sum()),
                    "err": round(float(np.median(e[m])), 4) if m.any() else None,
                }
            )
        out[name] = rows
    return out


def shift_metrics(preds: list[dict], gts: list[dict | None], first_tokens: list[str]) -> dict:
    """First-step DirAcc / FullAcc of decisions on boxes whose label is the direction to the GT depth."""
    idx = [i for i, g in enumerate(gts) if g is not None]
    targets = [
        target_action((prediction_box(preds[i]).depth - annotation_box(gts[i]).depth) / prediction_box(preds[i]).s_obj)
        for i in idx
    ]
    pred = [TOKEN_TO_ACTION[first_tokens[i]] for i in idx]
    m = first_step_metrics(pred, targets)
    m["target_share_pct"] = {
        a.tokens: round(100 * sum(t == a for t in targets) / max(len(targets), 1), 1) for a in ALL_ACTIONS
    }
    return m


def best_action_labels(preds: list[dict], gts: list[dict | None]) -> list:
    """Per matched box (in order), the action that raises its 3D IoU with GT the most
    (refine.gainhead.best_actions: <depth_ok> when no move raises it)."""
    from ..refine.gainhead import action_gains, best_actions

    idx = [i for i, g in enumerate(gts) if g is not None]
    return best_actions(action_gains([prediction_box(preds[i]) for i in idx], [annotation_box(gts[i]) for i in idx]))


def best_action_metrics(gts: list[dict | None], labels: list, first_tokens: list[str]) -> dict:
    """First-step DirAcc / FullAcc against the best-action labels (in-domain / out-of-domain too)."""
    idx = [i for i, g in enumerate(gts) if g is not None]
    pred = [TOKEN_TO_ACTION[first_tokens[i]] for i in idx]
    out = {k: v for k, v in first_step_metrics(pred, labels).items() if k in ("DirAcc", "FullAcc", "n")}
    out["label_share_pct"] = {
        a.tokens: round(100 * sum(t == a for t in labels) / max(len(labels), 1), 1) for a in ALL_ACTIONS
    }
    for name, want in (("in_training_domain", True), ("occluded_truncated_or_small", False)):
        keep = [k for k, i in enumerate(idx) if is_clean(gts[i]) == want]
        m = first_step_metrics([pred[k] for k in keep], [labels[k] for k in keep])
        out[name] = {k: m[k] for k in ("DirAcc", "FullAcc", "n")}
    return out


def is_clean(gt: dict, cfg=None) -> bool:
    """The GT object lies in the training filter's domain (paper thresholds, FilterConfig): visible
    >= 0.8, truncated <= 0.05, tight 2D box >= 32 px a side. Used to split the shift study only."""
    from ..config import FilterConfig

    cfg = cfg or FilterConfig()
    t = gt.get("bbox2D_tight") or [-1, -1, -1, -1]
    vis, trunc = float(gt.get("visibility", -1)), float(gt.get("truncation", -1))
    return (
        (vis < 0 or vis >= cfg.min_visibility)
        and trunc <= cfg.max_truncation
        and min(t[2] - t[0], t[3] - t[1]) >= cfg.min_footprint_px
    )


def shift_by_domain(preds: list[dict], gts: list[dict | None], first_tokens: list[str]) -> dict:
    """shift_metrics of the detector boxes split by whether the GT object passes the training filter
    (an occluded / truncated object's crop frames only its visible part, unlike any training crop)."""
    out = {}
    for name, want in (("in_training_domain", True), ("occluded_truncated_or_small", False)):
        idx = [i for i, g in enumerate(gts) if g is not None and is_clean(g) == want]
        m = shift_metrics([preds[i] for i in idx], [gts[i] for i in idx], [first_tokens[i] for i in idx])
        out[name] = {k: m[k] for k in ("DirAcc", "FullAcc", "n", "confusion_direction")}
    return out


FACTORS = {
    "depth only": (False, False, False),
    "+ dims": (True, False, False),
    "+ rotation": (False, True, False),
    "+ lateral position": (False, False, True),
    "+ dims + rotation": (True, True, False),
    "all (the detector's box)": (True, True, True),
}


def factor_box(pred: dict, gt: dict, dims: bool, rot: bool, lateral: bool):
    """The GT box at the detector's depth (on the GT ray) with some of the detector's errors put back:
    its dims, its rotation, its centre (= its own ray: the lateral / projected-position error)."""
    from ..geometry.box import Box3D

    b, g = prediction_box(pred), annotation_box(gt).with_depth(prediction_box(pred).depth)
    return Box3D(b.center if lateral else g.center, b.dims if dims else g.dims, b.R if rot else g.R)


def error_factor_study(test: TestSet, preds: list[dict], gts: list[dict | None], decider, chunk: int = 256) -> dict:
    """Which of the detector's errors hides the depth cue: first-step DirAcc / FullAcc (label = the
    direction to the GT depth) on the in-training-domain matched objects, starting from depth-only
    boxes and adding the detector's dims / rotation / lateral error one at a time."""
    pairs = [(p, g) for p, g in zip(preds, gts) if g is not None and is_clean(g)]
    out = {}
    for name, flags in FACTORS.items():
        ps = [with_box(p, factor_box(p, g, *flags)) for p, g in pairs]
        res = refine_all(test, ps, decider, 1, None, chunk)
        m = shift_metrics(ps, [g for _, g in pairs], [r.tokens[0] for r in res])
        out[name] = {k: m[k] for k in ("DirAcc", "FullAcc", "n")}
    return out


def depth_only_predictions(preds: list[dict], gts: list[dict | None]) -> tuple[list[dict], list[dict]]:
    """GT boxes moved along their ray to the detector's depth (the same depth error, nothing else)."""
    out, kept = [], []
    for p, g in zip(preds, gts):
        if g is None:
            continue
        out.append(with_box(p, factor_box(p, g, False, False, False)))
        kept.append(g)
    return out, kept


def iou_change(preds: list[dict], after: list, gts: list[dict | None]) -> dict:
    """Per matched box: the 3D IoU with its GT before / after; shares improved / worsened / unchanged."""
    from ..geometry.iou import box3d_iou

    idx = [i for i, g in enumerate(gts) if g is not None]
    if not idx:
        return {"n": 0}
    iou = lambda b, g: float(box3d_iou(b.corners()[None], annotation_box(g).corners()[None])[0, 0])  # noqa: E731
    before = np.array([iou(prediction_box(preds[i]), gts[i]) for i in idx])
    now = np.array([iou(after[i], gts[i]) for i in idx])
    d = now - before
    return {
        "n": len(idx),
        "mean_iou_before": round(float(before.mean()), 4),
        "mean_iou_after": round(float(now.mean()), 4),
        "mean_delta_iou": round(float(d.mean()), 4),
        "improved_pct": round(100 * float(np.mean(d > 1e-9)), 1),
        "worsened_pct": round(100 * float(np.mean(d < -1e-9)), 1),
        "unchanged_pct": round(100 * float(np.mean(np.abs(d) <= 1e-9)), 1),
    }


def run_backend(
    test: TestSet,
    preds: list[dict],
    gts,
    spec: str,
    decider,
    cfg,
    workdir: Path,
    progress: bool,
    n_boot: int = 200,
    seed: int = 0,
    best_labels: list | None = None,
) -> tuple[dict, list]:
    from ..eval.bootstrap import paired_bootstrap

    t0 = time.perf_counter()
    results = refine_all(test, preds, decider, cfg.t_max, None, cfg.chunk, progress)
    refined = refined_predictions(preds, results, decider.name)
    seconds = time.perf_counter() - t0
    before_d = np.array([prediction_box(p).depth for p in preds])
    after_d = np.array([r.box.depth for r in results])
    dep_preds, dep_gts = depth_only_predictions(preds, gts)
    dep_results = refine_all(test, dep_preds, decider, cfg.t_max, None, cfg.chunk, progress)
    dep_refined = refined_predictions(dep_preds, dep_results, decider.name)
    row = {
        "spec": spec,
        "backend": display_name(spec, decider),
        "stand_in": stand_in_note(decider.name),
        "after": ap3d(test, refined, cfg.groups),
        "kitti_after": {o: kitti_ap(test, cfg.kitti_dataset, refined, workdir, o) for o in ("strict", "loose")},
        "termination": termination(results),
        "depth_after": depth_stats(preds, gts, after_d),
        "change": improvement(before_d, after_d, gts),
        "iou_change": iou_change(preds, [r.box for r in results], gts),
        "delta_ci": paired_bootstrap(
            test.datasets, preds, refined, n_boot, seed, names=[test.name_of(k) for k in range(len(test.datasets))]
        ),
        "depth_error_by_distance": binned_errors(test, preds, gts, after_d),
        "shift": {
            "detector_boxes": shift_metrics(preds, gts, [r.tokens[0] for r in results]),
            "depth_only_gt_boxes": shift_metrics(dep_preds, dep_gts, [r.tokens[0] for r in dep_results]),
            "detector_boxes_by_domain": shift_by_domain(preds, gts, [r.tokens[0] for r in results]),
            "detector_boxes_best_action": best_action_metrics(
                gts,
                best_action_labels(preds, gts) if best_labels is None else best_labels,
                [r.tokens[0] for r in results],
            ),
            "error_factors": error_factor_study(test, preds, gts, decider, cfg.chunk),
            "depth_only_ap3d": {
                "before": ap3d(test, dep_preds, cfg.groups)["overall"],
                "after": ap3d(test, dep_refined, cfg.groups)["overall"],
            },
        },
        "seconds": round(seconds, 1),
    }
    return row, results


def delta(after: dict, before: dict) -> dict:
    out = {
        k: None
        if after["overall"][k] is None or before["overall"][k] is None
        else round(after["overall"][k] - before["overall"][k], 2)
        for k in before["overall"]
    }
    out["per_dataset"] = {
        n: None
        if after["per_dataset"][n]["AP3D"] is None or v["AP3D"] is None
        else round(after["per_dataset"][n]["AP3D"] - v["AP3D"], 2)
        for n, v in before["per_dataset"].items()
    }
    return out


def load_predictions(test: TestSet, det_dir: Path, suffix: str = "") -> list[dict]:
    """The detector's results for every test file: `<stem><suffix>.json` in det_dir (the same file
    name for the detect stage; suffix "_results" for the autolabel stage's labels)."""
    from ..io.omni3d import load_results

    preds = []
    for f in test.files:
        preds += load_results(Path(det_dir) / f"{f.stem}{suffix}.json")[0]
    return preds


def run_closed_set(
    cfg,
    det_dir: str | Path,
    metrics_dir: str | Path,
    plots_dir: str | Path,
    detector_run: dict | None = None,
    progress: bool = True,
    n_boot: int = 200,
    seed: int = 0,
) -> dict:
    """Experiment (a); writes metrics/closed_set.json, plot CSVs and the gallery; returns the record."""
    from ..detector.train import expand_globs

    metrics_dir, plots_dir = Path(metrics_dir), Path(plots_dir)
    test = TestSet.load(expand_globs(cfg.test), cfg.image_root)
    preds = load_predictions(test, Path(det_dir))
    gts = evaluated_only(preds, matched_gt(test, preds, cfg.oracle_match_iou))
    before_d = np.array([prediction_box(p).depth for p in preds])
    record = {
        "experiment": "closed_set",
        "protocol": "Omni3D AP3D (refineany3d.eval.omni3d); KITTI R40 via convert to-kitti",
        "detector": {
            "name": (preds[0].get("detector") if preds else None),
            "predictions": len(preds),
            "matched": sum(g is not None for g in gts),
            "matched_note": "per-object statistics are over "
            "predictions matched to a GT box of an evaluated (Omni3D-50) class",
            "boxes2d": "GT 2D boxes (the paper's w/ GT 2D box setting)",
            "train": (detector_run or {}).get("train"),
        },
        "test_files": [str(f) for f in test.files],
        "t_max": cfg.t_max,
        "before": ap3d(test, preds, cfg.groups),
        "kitti_before": {o: kitti_ap(test, cfg.kitti_dataset, preds, metrics_dir, o) for o in ("strict", "loose")},
        "depth_before": depth_stats(preds, gts, before_d),
        "depth_error_by_distance_before": binned_errors(test, preds, gts, before_d),
        "backends": {},
    }
    backends, skipped = make_backends(cfg.backends, cfg.optional, cfg.threads)
    record["skipped_backends"] = skipped
    best = best_action_labels(preds, gts)
    gallery_results = None
    for spec, decider in backends:
        row, results = run_backend(test, preds, gts, spec, decider, cfg, metrics_dir, progress, n_boot, seed, best)
        row["delta"] = delta(row["after"], record["before"])
        record["backends"][spec] = row
        if spec == cfg.gallery_backend:
            gallery_results = (display_name(spec, decider), results, crop_of(decider))
    if gallery_results is not None:
        record["gallery"] = write_gallery(test, preds, gts, *gallery_results, plots_dir / "gallery", cfg.gallery)
    atomic_write_json(metrics_dir / "closed_set.json", record, indent=1)
    write_plot_data(record, plots_dir / "experiments")
    return record


# ---------------------------------------------------------------- gallery and plot data


def gallery_picks(preds: list[dict], gts, results, n: int) -> list[int]:
    """Up to n objects: the biggest depth moves among matched ones, half improved, then the rest,
    plus an unchanged one (<depth_ok> at the 1st call) when there is one."""
    idx = [i for i, g in enumerate(gts) if g is not None]
    z = {i: annotation_box(gts[i]).depth for i in idx}
    gain = {i: abs(results[i].depths[0] - z[i]) - abs(results[i].box.depth - z[i]) for i in idx}
    moved = sorted(
        (i for i in idx if results[i].box.depth != results[i].depths[0]),
        key=lambda i: -abs(results[i].box.depth - results[i].depths[0]) / prediction_box(preds[i]).s_obj,
    )
    good = [i for i in moved if gain[i] > 0][: max(n - n // 2 - 1, 0)]
    bad = [i for i in moved if gain[i] <= 0][: n // 2]
    ok = [i for i in idx if results[i].exit_step == 1][:1]
    return (good + bad + ok)[:n]


def write_gallery(
    test: TestSet, preds: list[dict], gts, backend: str, results, spec, folder: Path, n: int
) -> list[dict]:
    """One PNG per picked object: its crop with the input box (red) and refined box (green)."""
    from ..imagefile import read_rgb
    from ..refine.predictions import prediction_box2d
    from ..render import crop_image, render_sample

    items = []
    for old in folder.glob("*.png") if folder.is_dir() else []:  # a previous run's pictures
        old.unlink()
    for k, i in enumerate(gallery_picks(preds, gts, results, n)):
        p, r = preds[i], results[i]
        image = test.images[int(p["image_id"])]
        cam = test.camera(int(p["image_id"]))
        box = prediction_box(p)
        t = spec.around(prediction_box2d(p, box, cam))  # the crop the backend itself saw (a CropSpec)
        crop = crop_image(read_rgb(test.image_root / image["file_path"]), t)
        pic = render_sample(render_sample(crop, t, box, cam.K, color=(255, 0, 0), thickness=3), t, r.box, cam.K)
        name = f"{k:02d}_{int(p['image_id'])}_{int(p.get('ann_id', -1))}.png"
        ok, buf = cv2.imencode(".png", cv2.cvtColor(pic, cv2.COLOR_RGB2BGR))
        atomic_write_bytes(folder / name, buf.tobytes())
        z = annotation_box(gts[i]).depth
        items.append(
            {
                "file": name,
                "category": p.get("category_name", ""),
                "backend": backend,
                "tokens": r.tokens,
                "depth_in": round(r.depths[0], 3),
                "depth_out": round(r.box.depth, 3),
                "depth_gt": round(z, 3),
                "depths": [round(d, 3) for d in r.depths],
            }
        )
    atomic_write_json(folder / "gallery.json", items, indent=1)
    return items


def write_plot_data(record: dict, folder: Path) -> None:
    """CSV files for `dvc plots` (and the report): depth error vs distance, per-category AP."""
    rows = ["dataset,bin,variant,err,n"]
    variants = {
        "detector": record["depth_error_by_distance_before"],
        **{b["backend"]: b["depth_error_by_distance"] for b in record["backends"].values()},
    }
    for variant, per_ds in variants.items():
        for ds, bins in per_ds.items():
            for b in bins:
                label = f"{b['lo']:g}-{b['hi']:g}" if b["hi"] is not None else f">{b['lo']:g}"
                rows.append(f"{ds},{label},{variant},{'' if b['err'] is None else b['err']},{b['n']}")
    atomic_write_text(folder / "depth_error_vs_distance.csv", "\n".join(rows) + "\n")
    cats = ["category,variant,AP3D"]
    variants = {"detector": record["before"], **{b["backend"]: b["after"] for b in record["backends"].values()}}
    for variant, res in variants.items():
        for c, v in sorted(res["per_category"].items()):
            cats.append(f"{c},{variant},{'' if v is None else v}")
    atomic_write_text(folder / "per_category_ap.csv", "\n".join(cats) + "\n")


__all__ = ["display_name", "make_backends", "run_closed_set", "shift_metrics", "termination"]

"""Train the visual IoU-gain head (stage train_visual_head; refineany3d.refine.visualhead).

* detector states: the gain head's (experiments.gain_head): every cross-fitted detector box of the
  train split matched to its GT and six copies moved by each moving action, with their scene
  features, plus the CNN's probabilities on the crop the loop would render for that state (the
  crop built around the detector's own 2D box, exactly as at inference);
* slot states: the paper's perturbed-GT samples of the train split (the perturb stage's draw and
  crops, `visual_head.slot_max_objects` annotations per file), no detector score and no scene, so
  the head also learns the regime Refine3D measures;
* target per state: the exact change of 3D IoU with GT of each moving action (refine.gainhead.action_gains);
* per sub-dataset an MLP (gain_head.hidden, epochs, lr, ...) on both, one per seed
  (visual_head.seeds); `margin` (boxes with a detector score) chosen on val AP3D through the real
  loop with the bootstrap "never move" rule; `margin_no_score` (boxes without one) chosen on the val
  split's slot samples by first-call DirAcc (ties: the larger margin);
* with visual_head.plans a second model per seed (`plans_seed<s>`) on the same states plus the
  detector boxes' copies moved to each scene plan's depth, scoring those plans beside the 6 moves
  (a slot state has no scene, so no plan: its plan targets are left out of the loss).
The test split is never read here. The number of configurations tried is recorded.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..refine.fusion import FusionModel
from ..refine.gainhead import action_gains
from ..refine.regressor import FEATURES, features
from ..refine.visualhead import ALL_FEATURES, VisualDatasetHead, VisualGainHeadDecider, VisualGainHeadModel, cnn_probs
from .common import TestSet, ap3d, evaluated_only, matched_gt
from .gain_head import (
    fit_mlp,
    head_quality,
    image_states,
    prediction_accounting,
    refined_val,
    select_margins,
    without_plans,
)

Table = dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # per dataset: X, gains, plan-copy flags


def image_probs(test: TestSet, preds: list[dict], image_id: int, rows: list[int], states: list, cnn, name: str):
    """(S, 6) the CNN's probabilities on each state's rendered crop, the crop built around the
    detector's own 2D box (refine.predictions.objects_of_image, as the loop does)."""
    from ..imagefile import read_rgb
    from ..refine.loop import make_query
    from ..refine.predictions import objects_of_image
    from ..render import crop_image, crop_of

    image = test.images[image_id]
    rgb = read_rgb(test.image_root / image["file_path"])
    records = {i: f"prediction[{i}]" for i in rows}
    objs = objects_of_image(
        image, rgb, test.camera(image_id), [(i, preds[i]) for i in rows], records, "<predictions>", name, crop_of(cnn)
    )
    by_row = dict(zip(rows, objs))
    for i in {i for i, _ in states}:
        by_row[i].crop = crop_image(rgb, by_row[i].transform)  # (S, S, 3)
    return cnn_probs(cnn, [make_query(by_row[i], box) for i, box in states])


def split_probs(test, preds, image_id, rows, states, copy: np.ndarray, cnn, name: str) -> np.ndarray:
    """(S, 6) image_probs of the states, the plan copies' in a call of their own: the other states'
    batches are then those of a table without plans, so the steps-only head sees the same inputs."""
    out = np.zeros((len(states), 6))
    for flag in (False, True):
        idx = np.flatnonzero(copy == flag)
        if len(idx):
            out[idx] = image_probs(test, preds, image_id, rows, [states[i] for i in idx], cnn, name)
    return out


def detector_table(
    test: TestSet,
    preds: list[dict],
    fusion: FusionModel,
    cnn,
    with_moves: bool,
    progress: str,
    plans: Sequence[str] = (),
) -> Table:
    """Per dataset: (M, F + 7) features (scene, has_score, CNN), (M, 7 + P) gains and (M,) plan-copy
    flags of every matched detector box (and its copies moved by each action and each scene plan)."""
    from tqdm import tqdm

    from .scene_fusion import by_image

    gts = evaluated_only(preds, matched_gt(test, preds))
    tables: dict[str, tuple[list, list, list]] = {}
    groups = by_image(list(range(len(preds))), preds)
    for image_id, rows in tqdm(groups.items(), desc=f"detector states {progress}", unit="img", disable=not progress):
        name = test.name_of(test.owner[image_id])
        cal = fusion.for_dataset(name)
        states: list = []
        copies: list = []
        if cal is None:
            continue
        X, G = image_states(test, preds, gts, rows, cal, with_moves, states, plans, copies)
        if not X:
            continue
        P = split_probs(test, preds, image_id, rows, states, np.asarray(copies, dtype=bool), cnn, name)  # (S, 6)
        tx, tg, tc = tables.setdefault(name, ([], [], []))
        tx.append(np.concatenate([np.asarray(X), np.ones((len(X), 1)), P], axis=1))  # has_score = 1
        tg.append(np.asarray(G))
        tc += copies
    return {k: (np.concatenate(x), np.concatenate(g), np.asarray(c, dtype=bool)) for k, (x, g, c) in tables.items()}


def slot_table(
    files: Sequence[Path],
    image_root,
    params,
    fusion,
    cnn,
    max_objects: int,
    progress: str,
    accounting=None,
    n_plans: int = 0,
):
    """Per dataset: (M, F + 7) features, (M, 7 + n_plans) gains (a plan's: nan, a slot state has no
    scene) and the (M,) target directions of the perturbed-GT slot samples of these files (no
    detector score, no scene: what Refine3D feeds a visual backend); `accounting`, a dict, receives
    each file's annotation / sample accounting (filtered out, not sampled, rejected with reasons:
    experiments.refine3d.build_test_set)."""
    from tqdm import tqdm

    from ..refine.loop import make_query
    from .refine3d import CropCache, build_test_set, refine_objects_of

    out: dict[str, tuple[list, list, list]] = {}
    for f in files:
        ts = build_test_set(
            [{"dataset": str(f), "image_root": str(image_root)}],
            params.filter,
            params.perturb,
            params.visual_head.slot_seed,
            max_objects,
        )
        if accounting is not None:
            accounting[str(f)] = ts.accounting
        cache = CropCache()
        for i in tqdm(range(0, len(ts.samples), 256), desc=f"slot states {progress} {f.stem}", disable=not progress):
            chunk = ts.samples[i : i + 256]
            objs = refine_objects_of(ts, chunk, cache)
            name = ts.objects[chunk[0].obj].dataset
            cal = fusion.for_dataset(name)
            if cal is None:
                raise ValueError(f"{f}: sub-dataset {name!r} has no scene-fusion calibration (stage calibrate_fusion)")
            P = cnn_probs(cnn, [make_query(o, o.box) for o in objs])  # (B, 6)
            S = [features(o.box, o.box2d, None, o.K, o.image_size, None, cal, o.category) for o in objs]
            G = action_gains([s.box for s in chunk], [ts.objects[s.obj].gt for s in chunk])  # (B, 7)
            G = np.concatenate([G, np.full((len(G), n_plans), np.nan)], axis=1)  # (B, 7 + n_plans)
            tx, tg, tt = out.setdefault(name, ([], [], []))
            tx.append(np.concatenate([np.stack(S), np.zeros((len(S), 1)), P], axis=1))  # has_score = 0
            tg.append(G)
            tt += [int(s.target.direction) for s in chunk]
    return {k: (np.concatenate(x), np.concatenate(g), np.asarray(t)) for k, (x, g, t) in out.items()}


def dir_acc_at(head: VisualDatasetHead, X: np.ndarray, targets: np.ndarray, margin: float) -> float:
    """% of slot samples (no detector score) whose first-call direction at this margin equals the target's."""
    trial = VisualDatasetHead(head.mlp, head.margin, margin)
    dirs = np.array([int(a.direction) for a in trial.decide(X, [None] * len(X))])
    return round(100 * float(np.mean(dirs == targets)), 2)


def select_no_score_margins(model: VisualGainHeadModel, vslots: dict, margins: Sequence[float]) -> dict:
    """Per dataset the margin for boxes without a detector score: the val slot DirAcc-best (ties: larger)."""
    out = {}
    for name, head in model.datasets.items():
        if name not in vslots:
            out[name] = {"margin_no_score": head.margin_no_score, "skipped": "no val slot samples"}
            continue
        X, _, t = vslots[name]
        acc = {m: dir_acc_at(head, X, t, m) for m in margins}
        head.margin_no_score = max(acc, key=lambda m: (acc[m], m))
        out[name] = {"margin_no_score": head.margin_no_score, "val_slot_DirAcc_by_margin": acc, "n": int(len(t))}
    return out


def merged(det: Table, slots: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per dataset the detector states and the slot states stacked (features, gains)."""
    names = sorted(set(det) | set(slots))
    out = {}
    for n in names:
        xs = [t[n][0] for t in (det, slots) if n in t]
        gs = [t[n][1] for t in (det, slots) if n in t]
        out[n] = (np.concatenate(xs), np.concatenate(gs))
    return out


def steps_only(det: Table, slots: dict) -> tuple[Table, dict]:
    """The tables without plans: no plan copies, no plan columns (experiments.gain_head.without_plans)."""
    return {k: without_plans(t) for k, t in det.items()}, {k: (x, g[:, :7], t) for k, (x, g, t) in slots.items()}


def fit_heads(det: Table, slots: dict, vdet: Table, gh, seed: int, model: VisualGainHeadModel) -> dict:
    """Per sub-dataset with enough detector states an MLP on the merged states, set on the model;
    returns the per-dataset quality record (val detector boxes)."""
    quality = {}
    for name, (X, G) in merged(det, slots).items():
        if (
            name not in det
            or (~det[name][2]).sum() < gh.min_train_objects * 7
            or len(vdet.get(name, ([],))[0]) < gh.min_val_objects
        ):
            quality[name] = {"skipped": "too few detector states"}
            continue
        mlp = fit_mlp(X, G, gh.hidden, gh.epochs, gh.lr, gh.weight_decay, gh.batch, seed)
        model.datasets[name] = VisualDatasetHead(mlp)
        quality[name] = {
            "train_states_detector": int(len(det[name][0])),
            "train_states_slots": int(len(slots.get(name, ([],))[0])),
            "val_detector_boxes": head_quality(mlp, *vdet[name][:2]),
        }
    return quality


def train_one_visual(params, tables: tuple, plans: Sequence[str], val, vp, cnn, seed: int, info: dict):
    """One seed's model on (det, slots, vdet, vslots) tables (per dataset an MLP; the margins of both
    regimes chosen on val) and its record."""
    cfg, gh, ex = params.visual_head, params.gain_head, params.experiments
    det, slots, vdet, vslots = tables
    model = VisualGainHeadModel(info["fusion"], cfg.cnn, plans=tuple(plans))
    quality = fit_heads(det, slots, vdet, gh, seed, model)
    decider_of = lambda m: VisualGainHeadDecider(m, cnn=cnn)  # noqa: E731 (one CNN session for every run)
    args = (gh.margins, ex.groups, ex.t_max, ex.chunk, params.scene.n_boot, seed, decider_of)
    selection = select_margins(val, vp, model, *args)
    no_score = select_no_score_margins(model, vslots, cfg.margins_no_score)
    n_tried = selection["configurations_tried"] + len(cfg.margins_no_score)
    model.info = {
        "trained_on": "cross-fitted detector boxes of the train split with their action-moved copies"
        + (f" (and plan-moved copies: {list(plans)})" if plans else "")
        + ", and the train split's perturbed-GT slot samples",
        "cnn": cfg.cnn,
        "crossfit_dir": info["crossfit_dir"],
        "selected_on": info["selected_on"],
        "seed": seed,
        "configurations_tried": n_tried,
        "note": "visual learned refiner (refineany3d.refine.visualhead); the CNN is the stand-in for the VLM",
    }
    final = refined_val(val, vp, model, ex.t_max, ex.chunk, decider_of)
    record = {
        "val_AP3D_visual_head": ap3d(val, final, ex.groups)["overall"],
        "selection": selection,
        "no_score_selection": no_score,
        "val_head_quality": quality,
        "configurations_tried": n_tried,
    }
    return model, record


def train_visual_heads(params, train_files, val_files, crossfit_dir, det_dir, fusion_path, progress: bool = True):
    """One visual gain-head model per seed of params.visual_head.seeds, keyed by its file stem
    (`seed<s>`; with visual_head.plans also `plans_seed<s>`, the head that scores the scene plans
    too), and the training record."""
    from ..refine.backends import make_decider
    from .closed_set import load_predictions

    t0 = time.perf_counter()
    cfg, root = params.visual_head, params.detector.image_root
    plans = tuple(cfg.plans)
    fusion = FusionModel.load(fusion_path)
    cnn = make_decider(cfg.cnn, threads=params.experiments.threads)
    train, val = TestSet.load(train_files, root), TestSet.load(val_files, root)
    tp, vp = load_predictions(train, Path(crossfit_dir)), load_predictions(val, Path(det_dir))
    acc = {"train": {"detector": prediction_accounting(train, tp, fusion), "slots": {}}}
    acc["val"] = {"detector": prediction_accounting(val, vp, fusion), "slots": {}}
    tag = lambda split: split if progress else ""  # noqa: E731
    det = detector_table(train, tp, fusion, cnn, True, tag("train"), plans)
    slot_args = (root, params, fusion, cnn)
    slots = slot_table(train_files, *slot_args, cfg.slot_max_objects, tag("train"), acc["train"]["slots"], len(plans))
    vdet = detector_table(val, vp, fusion, cnn, False, tag("val"), plans)
    vslots = slot_table(val_files, *slot_args, cfg.val_slot_max_objects, tag("val"), acc["val"]["slots"], len(plans))
    full = (det, slots, vdet, vslots)
    steps = (*steps_only(det, slots), *steps_only(vdet, vslots))
    info = {"fusion": fusion, "crossfit_dir": str(crossfit_dir), "selected_on": [str(f) for f in val_files]}
    models, seeds, plan_seeds = {}, {}, {}
    for seed in cfg.seeds:
        models[f"seed{seed}"], seeds[seed] = train_one_visual(params, steps, (), val, vp, cnn, seed, info)
        if plans:
            models[f"plans_seed{seed}"], plan_seeds[seed] = train_one_visual(
                params, full, plans, val, vp, cnn, seed, info
            )
    record = {
        "val_AP3D_detector": ap3d(val, vp, params.experiments.groups)["overall"],
        "cnn": cfg.cnn,
        "features": list(ALL_FEATURES),
        "scene_features": len(FEATURES),
        "seeds": seeds,
        **({"plans": list(plans), "plans_seeds": plan_seeds} if plans else {}),
        "configurations_tried": sum(s["configurations_tried"] for r in (seeds, plan_seeds) for s in r.values()),
        "train_predictions": len(tp),
        "train_states": {n: int(len(x)) for n, (x, _) in merged(*steps[:2]).items()},
        **({"train_states_plans": {n: int(len(x)) for n, (x, _) in merged(det, slots).items()}} if plans else {}),
        "accounting": acc,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return models, record


def evaluate_visual_heads(params, models: Sequence[str], det_dir, out, progress: bool = True) -> dict:
    """Stage evaluate_visual_head: the closed set of every seed's model in ONE run (the same test
    files and bootstrap as stage evaluate) and Refine3D of the first steps-only model and of the first
    plan head (`plans_seed*.json`, when listed) on every split (a visual backend: each sample judged
    on its crop, no detector score) -> metrics/visual_head_eval.json."""
    from .detbox_eval import refine3d_rows, score_closed_set

    r, rows = score_closed_set(params, list(models), Path(det_dir), Path(out), progress)
    head = {"before": r["before"]["overall"], "depth_before": r["depth_before"]}
    plan_models = [m for m in models if Path(m).name.startswith("plans_")]
    steps_models = [m for m in models if m not in plan_models]
    return {
        "models": list(models),
        "closed_set": {s: {**head, **row} for s, row in rows.items()},
        "refine3d": refine3d_rows(params, (steps_models or models)[0], Path(out), progress),
        **({"refine3d_plans": refine3d_rows(params, plan_models[0], Path(out), progress)} if plan_models else {}),
        "note": "one cross-fitting seed, one model per training seed; the test split scored once per model; "
        "Refine3D of the first model of each kind",
    }


__all__ = ["detector_table", "evaluate_visual_heads", "slot_table", "train_visual_heads"]

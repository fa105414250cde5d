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
  split's slot samples by first-call DirAcc (ties: the larger margin).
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
from .gain_head import fit_mlp, head_quality, image_states, prediction_accounting, refined_val, select_margins

Table = dict[str, tuple[np.ndarray, np.ndarray]]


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


def detector_table(
    test: TestSet, preds: list[dict], fusion: FusionModel, cnn, with_moves: bool, progress: str
) -> Table:
    """Per dataset: (M, F + 7) features (scene, has_score, CNN) and (M, 7) gains of every matched
    detector box (and its moved copies)."""
    from tqdm import tqdm

    from .scene_fusion import by_image

    gts = evaluated_only(preds, matched_gt(test, preds))
    tables: dict[str, tuple[list, list]] = {}
    groups = by_image(list(range(len(preds))), preds)
    for image_id, rows in tqdm(groups.items(), desc=f"detector states {progress}", unit="img", disable=not progress):
        name = test.name_of(test.owner[image_id])
        cal = fusion.for_dataset(name)
        states: list = []
        X, G = image_states(test, preds, gts, rows, cal, with_moves, states) if cal is not None else ([], [])
        if not X:
            continue
        P = image_probs(test, preds, image_id, rows, states, cnn, name)  # (S, 6)
        tx, tg = tables.setdefault(name, ([], []))
        tx.append(np.concatenate([np.asarray(X), np.ones((len(X), 1)), P], axis=1))  # has_score = 1
        tg.append(np.asarray(G))
    return {k: (np.concatenate(x), np.concatenate(g)) for k, (x, g) in tables.items()}


def slot_table(
    files: Sequence[Path], image_root, params, fusion, cnn, max_objects: int, progress: str, accounting=None
):
    """Per dataset: (M, F + 7) features, (M, 7) gains and the (M,) target directions of the
    perturbed-GT slot samples of these files (no detector score, no scene: what Refine3D feeds a
    visual backend); `accounting`, a dict, receives each file's annotation / sample accounting
    (filtered out, not sampled, rejected with reasons: experiments.refine3d.build_test_set)."""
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


def merged(det: Table, slots: dict) -> Table:
    """Per dataset the detector states and the slot states stacked."""
    names = sorted(set(det) | set(slots))
    out = {}
    for n in names:
        xs = [t[n][0] for t in (det, slots) if n in t]
        gs = [t[n][1] for t in (det, slots) if n in t]
        out[n] = (np.concatenate(xs), np.concatenate(gs))
    return out


def train_visual_heads(params, train_files, val_files, crossfit_dir, det_dir, fusion_path, progress: bool = True):
    """One visual gain-head model per seed of params.visual_head.seeds, and the training record."""
    from ..refine.backends import make_decider
    from .closed_set import load_predictions

    t0 = time.perf_counter()
    cfg, gh, root = params.visual_head, params.gain_head, params.detector.image_root
    fusion = FusionModel.load(fusion_path)
    cnn = make_decider(cfg.cnn, threads=params.experiments.threads)
    train, val = TestSet.load(train_files, root), TestSet.load(val_files, root)
    tp, vp = load_predictions(train, Path(crossfit_dir)), load_predictions(val, Path(det_dir))
    acc = {"train": {"detector": prediction_accounting(train, tp, fusion), "slots": {}}}
    acc["val"] = {"detector": prediction_accounting(val, vp, fusion), "slots": {}}
    det = detector_table(train, tp, fusion, cnn, True, "train" if progress else "")
    slots = slot_table(
        train_files, root, params, fusion, cnn, cfg.slot_max_objects, "train" if progress else "", acc["train"]["slots"]
    )
    vdet = detector_table(val, vp, fusion, cnn, False, "val" if progress else "")
    vslots = slot_table(
        val_files, root, params, fusion, cnn, cfg.val_slot_max_objects, "val" if progress else "", acc["val"]["slots"]
    )
    tables = merged(det, slots)
    models, seeds = {}, {}
    for seed in cfg.seeds:
        model = VisualGainHeadModel(fusion, cfg.cnn)
        quality = {}
        for name, (X, G) in tables.items():
            if (
                name not in det
                or len(det[name][0]) < gh.min_train_objects * 7
                or len(vdet.get(name, ([],))[0]) < gh.min_val_objects
            ):
                quality[name] = {"skipped": "too few detector states"}
                continue
            mlp = fit_mlp(X, G, gh.hidden, gh.epochs, gh.lr, gh.weight_decay, gh.batch, seed)
            model.datasets[name] = VisualDatasetHead(mlp)
            quality[name] = {
                "train_states_detector": int(len(det[name][0])),
                "train_states_slots": int(len(slots.get(name, ([],))[0])),
                "val_detector_boxes": head_quality(mlp, *vdet[name]),
            }
        decider_of = lambda m: VisualGainHeadDecider(m, cnn=cnn)  # noqa: E731 (one CNN session for every run)
        selection = select_margins(
            val,
            vp,
            model,
            gh.margins,
            params.experiments.groups,
            params.experiments.t_max,
            params.experiments.chunk,
            params.scene.n_boot,
            seed,
            decider_of,
        )
        no_score = select_no_score_margins(model, vslots, cfg.margins_no_score)
        n_tried = selection["configurations_tried"] + len(cfg.margins_no_score)
        model.info = {
            "trained_on": "cross-fitted detector boxes of the train split with their action-moved copies, and the "
            "train split's perturbed-GT slot samples",
            "cnn": cfg.cnn,
            "crossfit_dir": str(crossfit_dir),
            "selected_on": [str(f) for f in val_files],
            "seed": seed,
            "configurations_tried": n_tried,
            "note": "visual learned refiner (refineany3d.refine.visualhead); the CNN is the stand-in for the VLM",
        }
        final = refined_val(val, vp, model, params.experiments.t_max, params.experiments.chunk, decider_of)
        seeds[seed] = {
            "val_AP3D_visual_head": ap3d(val, final, params.experiments.groups)["overall"],
            "selection": selection,
            "no_score_selection": no_score,
            "val_head_quality": quality,
            "configurations_tried": n_tried,
        }
        models[seed] = model
    record = {
        "val_AP3D_detector": ap3d(val, vp, params.experiments.groups)["overall"],
        "cnn": cfg.cnn,
        "features": list(ALL_FEATURES),
        "scene_features": len(FEATURES),
        "seeds": seeds,
        "configurations_tried": sum(s["configurations_tried"] for s in seeds.values()),
        "train_predictions": len(tp),
        "train_states": {n: int(len(x)) for n, (x, _) in tables.items()},
        "accounting": acc,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return models, record


def evaluate_visual_heads(params, models: Sequence[str], det_dir, out, progress: bool = True) -> dict:
    """Stage evaluate_visual_head: the closed set of every seed's model in ONE run (the same test
    files and bootstrap as stage evaluate) and Refine3D of the first on every split (a visual
    backend: each sample judged on its crop, no detector score) -> metrics/visual_head_eval.json."""
    from .detbox_eval import refine3d_rows, score_closed_set

    r, rows = score_closed_set(params, list(models), Path(det_dir), Path(out), progress)
    head = {"before": r["before"]["overall"], "depth_before": r["depth_before"]}
    return {
        "models": list(models),
        "closed_set": {s: {**head, **row} for s, row in rows.items()},
        "refine3d": refine3d_rows(params, models[0], Path(out), progress),
        "note": "one cross-fitting seed, one model per training seed; the test split scored once per model; "
        "Refine3D of the first model",
    }


__all__ = ["detector_table", "evaluate_visual_heads", "slot_table", "train_visual_heads"]

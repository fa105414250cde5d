"""Train the per-action IoU-gain head (stage train_gain_head; refineany3d.refine.gainhead).

* states: every CROSS-FITTED detector box of the train split matched to its GT (stage crossfit:
  boxes from detectors that never saw those images, occluded and truncated ones included), plus
  six copies moved along its own ray by each moving action (the boxes a second call meets);
* target per state: the exact change of 3D IoU with GT of each of the 6 moving actions
  (refine.gainhead.action_gains; `<depth_ok>` is 0);
* features: refine.regressor.FEATURES under the val-calibrated scene-fusion model, with the 2D
  box the loop itself uses (refine.predictions.prediction_box2d);
* per sub-dataset an MLP (params gain_head.hidden) fitted by MSE on IoU points, one model per
  seed (gain_head.seeds); the margin (per-object abstention: move only when the best predicted
  gain clears it) chosen per dataset on val AP3D through the real loop (T_max from experiments),
  and "never move" where the paired image-bootstrap lower bound of the val gain is below 0.
The test split is never read here. The number of configurations tried is recorded.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..io.omni3d import annotation_box, prediction_box
from ..refine.fusion import FusionModel, image_hints
from ..refine.gainhead import (
    MLP,
    MOVES,
    Z_CLIP,
    DatasetGainHead,
    GainHeadDecider,
    GainHeadModel,
    action_gains,
    best_candidates,
    candidate_gains,
    moved,
    plan_depths,
)
from ..refine.regressor import FEATURES, features
from .common import (
    TestSet,
    ap3d,
    evaluated_only,
    matched_gt,
    never_move_unless_val_gain,
    refine_all,
    refined_predictions,
)


def image_states(
    test: TestSet,
    preds: list[dict],
    gts: list[dict | None],
    rows: list[int],
    cal,
    with_moves: bool,
    states=None,
    plans: Sequence[str] = (),
    plan_copies=None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Features (F,) and gains (7 + P,) of the matched boxes of ONE image (and their copies moved by
    each action and each scene plan); `states`, a list, receives (prediction index, state box) in
    the same order, and `plan_copies` a flag per state (True: a copy moved by a plan)."""
    from ..refine.predictions import prediction_box2d

    image_id = int(preds[rows[0]]["image_id"])
    cam = test.camera(image_id)
    size = (cam.width, cam.height)
    boxes = [prediction_box(preds[i]) for i in rows]
    boxes2d = [prediction_box2d(preds[i], b, cam) for i, b in zip(rows, boxes)]
    hints = image_hints(cal, boxes, boxes2d, cam.K, size)
    X, boxes_now, gt_boxes, P = [], [], [], []
    for i, box, b2, hint in zip(rows, boxes, boxes2d, hints):
        if gts[i] is None or preds[i].get("score") is None:
            continue
        score, cat = float(preds[i]["score"]), preds[i].get("category_name", "")
        here = plan_depths(plans, [box], [score], [hint], cal, [cat])[0]  # (P,)
        moves = [moved(box, a) for a in MOVES] if with_moves else []
        plan_moves = [box.with_depth(d) for d in here if np.isfinite(d)] if with_moves else []
        if plan_copies is not None:
            plan_copies += [False] * (1 + len(moves)) + [True] * len(plan_moves)
        copies = moves + plan_moves
        P += [here] + list(
            plan_depths(plans, copies, [score] * len(copies), [hint] * len(copies), cal, [cat] * len(copies))
        )
        for s in [box] + copies:
            X.append(features(s, b2, score, cam.K, size, hint, cal, cat))
            boxes_now.append(s)
            gt_boxes.append(annotation_box(gts[i]))
            if states is not None:
                states.append((i, s))
    plan_table = np.array(P).reshape(len(boxes_now), len(plans)) if plans else None  # (M, P)
    return X, list(action_gains(boxes_now, gt_boxes, plan_table))


def prediction_accounting(test: TestSet, preds: list[dict], fusion: FusionModel) -> dict[str, int]:
    """Where every detector prediction went when the state tables were built (gain_table,
    visual_head.detector_table): `used` ones gave states, each other one is counted under the first
    reason that dropped it, so predictions = used + the reasons."""
    gts = matched_gt(test, preds)
    out = dict.fromkeys(["predictions", "used", "no_calibration", "no_score", "no_gt_match", "not_evaluated_class"], 0)
    for p, g, g_eval in zip(preds, gts, evaluated_only(preds, gts)):
        out["predictions"] += 1
        if fusion.for_dataset(test.name_of(test.owner[int(p["image_id"])])) is None:
            out["no_calibration"] += 1
        elif p.get("score") is None:
            out["no_score"] += 1
        elif g is None:
            out["no_gt_match"] += 1
        elif g_eval is None:
            out["not_evaluated_class"] += 1
        else:
            out["used"] += 1
    return out


def gain_table(
    test: TestSet,
    preds: list[dict],
    fusion: FusionModel,
    with_moves: bool,
    progress: str = "",
    plans: Sequence[str] = (),
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per dataset: (M, F) features, (M, 7 + P) gains and (M,) plan-copy flags of every matched box
    and its moved copies (a table without the flagged rows and columns 7.. is the one without plans)."""
    from tqdm import tqdm

    from .scene_fusion import by_image

    gts = evaluated_only(preds, matched_gt(test, preds))
    tables: dict[str, tuple[list, list, list]] = {}
    groups = by_image(list(range(len(preds))), preds)
    for image_id, rows in tqdm(
        groups.items(), desc=f"gain table {progress}", unit="img", disable=not progress, leave=False
    ):
        name = test.name_of(test.owner[image_id])
        cal = fusion.for_dataset(name)
        if cal is None:
            continue
        tx, tg, tc = tables.setdefault(name, ([], [], []))
        X, G = image_states(test, preds, gts, rows, cal, with_moves, plans=plans, plan_copies=tc)
        tx += X
        tg += G
    width = 7 + len(plans)
    return {
        k: (np.array(x).reshape(-1, len(FEATURES)), np.array(g).reshape(-1, width), np.array(c, dtype=bool))
        for k, (x, g, c) in tables.items()
    }


def without_plans(table: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The steps-only table inside a gain_table entry: no plan copies, no plan columns."""
    X, G, copy = table
    return X[~copy], G[~copy, :7], copy[~copy]


def fit_mlp(
    X: np.ndarray,
    G: np.ndarray,
    hidden: Sequence[int],
    epochs: int,
    lr: float,
    weight_decay: float,
    batch: int,
    seed: int,
) -> MLP:
    """An MLP from (M, F) features to the (M, 6 + P) gains of the moving actions and the scene plans
    of (M, 7 + P) action_gains, fitted in IoU points (a plan's nan gain, no plan, is left out of the loss)."""
    import torch

    torch.manual_seed(seed)
    mu, sd = X.mean(axis=0), X.std(axis=0) + 1e-6
    Z = torch.tensor(np.clip((X - mu) / sd, -Z_CLIP, Z_CLIP), dtype=torch.float32)  # (M, F), as at inference
    C = candidate_gains(G)  # (M, 6 + P)
    mask = torch.tensor(np.isfinite(C), dtype=torch.float32) if not np.isfinite(C).all() else None
    T = torch.tensor(100.0 * np.nan_to_num(C), dtype=torch.float32)  # (M, 6 + P) IoU points
    sizes = [X.shape[1], *hidden, C.shape[1]]
    net = torch.nn.Sequential(
        *[
            m
            for k in range(len(sizes) - 1)
            for m in ([torch.nn.Linear(sizes[k], sizes[k + 1])] + ([torch.nn.ReLU()] if k < len(sizes) - 2 else []))
        ]
    )
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=weight_decay)
    steps = epochs * max(1, -(-len(Z) // batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        for idx in torch.randperm(len(Z), generator=gen).split(batch):
            if mask is None:
                loss = torch.nn.functional.mse_loss(net(Z[idx]), T[idx])
            else:
                loss = (((net(Z[idx]) - T[idx]) ** 2) * mask[idx]).sum() / mask[idx].sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    layers = [(m.weight.detach().double().numpy().T.copy(), m.bias.detach().double().numpy().copy()) for m in linears]
    W, b = layers[-1]
    layers[-1] = (W / 100.0, b / 100.0)  # back to IoU units
    return MLP(mu, sd, layers)


def head_quality(mlp: MLP, X: np.ndarray, G: np.ndarray) -> dict:
    """Val diagnostics on the detector's own boxes: MSE vs no-gain, best-action agreement, and the
    IoU a margin-0 argmax realises against the best action's."""
    C = candidate_gains(G)  # (M, 6 + P), nan where a plan has none
    P = mlp(X)  # (M, 6 + P)
    true_best = best_candidates(C)
    pred_best = best_candidates(np.where(np.isfinite(C), P, np.nan))
    chosen = np.where(pred_best >= 0, C[np.arange(len(C)), pred_best], 0.0)
    return {
        "objects": int(len(G)),
        "mse_iou_pts": round(float(np.nanmean((100 * (P - C)) ** 2)), 3),
        "mse_iou_pts_zero": round(float(np.nanmean((100 * C) ** 2)), 3),
        "best_action_agreement_pct": round(100 * float(np.mean(true_best == pred_best)), 1),
        "mean_gain_margin0_iou_pts": round(100 * float(np.mean(chosen)), 3),
        "mean_gain_best_iou_pts": round(100 * float(np.mean(np.maximum(np.nanmax(C, axis=1), 0.0))), 3),
    }


def refined_val(
    val: TestSet, vp: list[dict], model: GainHeadModel, t_max: int, chunk: int, decider_of=GainHeadDecider
) -> list[dict]:
    decider = decider_of(model)
    return refined_predictions(vp, refine_all(val, vp, decider, t_max, None, chunk), decider.name)


def select_margins(
    val: TestSet,
    vp: list[dict],
    model: GainHeadModel,
    margins: Sequence[float],
    groups: dict,
    t_max: int,
    chunk: int,
    n_boot: int,
    seed: int,
    decider_of=GainHeadDecider,
) -> dict:
    """Per dataset the val-AP3D-best margin (ties: the larger), then "never" where the bootstrap
    lower bound of the val gain is below 0. Sets the margins on the model; returns the record.
    `decider_of(model)`: the backend that refines with the model (the visual head's, say)."""

    base = ap3d(val, vp, groups)["per_dataset"]
    scores = {}
    for mg in margins:
        for head in model.datasets.values():
            head.margin = mg
        scores[mg] = ap3d(val, refined_val(val, vp, model, t_max, chunk, decider_of), groups)["per_dataset"]
    chosen = {}
    for name, head in model.datasets.items():
        mg = max(scores, key=lambda k: ((scores[k][name]["AP3D"] or -1), k))
        head.margin = mg
        chosen[name] = {"margin": mg, "val_AP3D": scores[mg][name]["AP3D"], "val_AP3D_detector": base[name]["AP3D"]}
    after = refined_val(val, vp, model, t_max, chunk, decider_of)
    never_move_unless_val_gain(val, vp, after, chosen, model.datasets, n_boot, seed)
    return {
        "chosen": chosen,
        "grid": [{"margin": k, **{n: v["AP3D"] for n, v in r.items()}} for k, r in scores.items()],
        "configurations_tried": len(scores),
    }


def train_one(
    tables, vtables, plans, val, vp, fusion, cfg, groups, t_max, chunk, n_boot, seed, crossfit_dir, val_files
):
    """One seed's model on one gain table (per dataset an MLP, margins chosen on val) and its record."""
    model = GainHeadModel(fusion, {}, {}, tuple(plans))
    quality = {}
    for name, (X, G, copy) in sorted(tables.items()):
        n_val = len(vtables.get(name, ([],))[0])
        if (~copy).sum() < cfg.min_train_objects * 7 or n_val < cfg.min_val_objects:
            quality[name] = {"skipped": f"{len(X)} train states / {n_val} val objects"}
            continue
        mlp = fit_mlp(X, G, cfg.hidden, cfg.epochs, cfg.lr, cfg.weight_decay, cfg.batch, seed)
        model.datasets[name] = DatasetGainHead(mlp)
        quality[name] = {"train_states": int(len(X)), **head_quality(mlp, *vtables[name][:2])}
    selection = select_margins(val, vp, model, cfg.margins, groups, t_max, chunk, n_boot, seed)
    model.info = {
        "trained_on": "cross-fitted detector boxes of the train split and their action-moved copies"
        + (f" (and plan-moved copies: {list(plans)})" if plans else ""),
        "crossfit_dir": str(crossfit_dir),
        "selected_on": [str(f) for f in val_files],
        "seed": seed,
        "configurations_tried": selection["configurations_tried"],
        "note": "non-visual learned refiner (refineany3d.refine.gainhead)",
    }
    final = refined_val(val, vp, model, t_max, chunk)
    rec = {
        "val_AP3D_gain_head": ap3d(val, final, groups)["overall"],
        "selection": selection,
        "val_head_quality": quality,
    }
    return model, rec


def train_gain_heads(
    train_files: Sequence[Path],
    val_files: Sequence[Path],
    image_root,
    crossfit_dir,
    det_dir,
    fusion_path,
    cfg,
    groups: dict,
    t_max: int,
    chunk: int,
    n_boot: int,
    progress: bool = True,
) -> tuple[dict[str, GainHeadModel], dict]:
    """One gain-head model per seed of cfg.seeds (a GainHeadConfig), keyed by its file stem
    (`seed<s>`; with cfg.plans also `plans_seed<s>`, the head that scores the scene plans too,
    trained on the same table with the plan copies), and the training record."""
    from .closed_set import load_predictions

    t0 = time.perf_counter()
    fusion = FusionModel.load(fusion_path)
    train = TestSet.load(train_files, image_root)
    tp = load_predictions(train, Path(crossfit_dir))
    plans = tuple(cfg.plans)
    tables = gain_table(train, tp, fusion, with_moves=True, progress="train" if progress else "", plans=plans)
    val = TestSet.load(val_files, image_root)
    vp = load_predictions(val, Path(det_dir))
    vtables = gain_table(val, vp, fusion, with_moves=False, progress="val" if progress else "", plans=plans)
    models, seeds, plan_seeds = {}, {}, {}
    steps, vsteps = ({k: without_plans(t) for k, t in tb.items()} for tb in (tables, vtables))
    for seed in cfg.seeds:
        args = (val, vp, fusion, cfg, groups, t_max, chunk, n_boot, seed, crossfit_dir, val_files)
        models[f"seed{seed}"], seeds[seed] = train_one(steps, vsteps, (), *args)
        if plans:
            models[f"plans_seed{seed}"], plan_seeds[seed] = train_one(tables, vtables, plans, *args)
    record = {
        "val_AP3D_detector": ap3d(val, vp, groups)["overall"],
        "seeds": seeds,
        **({"plans": list(plans), "plans_seeds": plan_seeds} if plans else {}),
        "configurations_tried": sum(
            s["selection"]["configurations_tried"] for r in (seeds, plan_seeds) for s in r.values()
        ),
        "train_predictions": len(tp),
        "train_accounting": prediction_accounting(train, tp, fusion),
        "val_accounting": prediction_accounting(val, vp, fusion),
        "hidden": list(cfg.hidden),
        "epochs": cfg.epochs,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return models, record


__all__ = [
    "action_gains",
    "fit_mlp",
    "gain_table",
    "image_states",
    "prediction_accounting",
    "select_margins",
    "train_gain_heads",
    "train_one",
    "without_plans",
]

"""Train the small CNN decision model (stage `train_decision`), the CPU stand-in for the VLM.

    python -m stages.train_decision --params params.yaml --samples data/samples.parquet --out models/decision

Samples are rendered on the fly (refineany3d.decision.data); the loss is cross-entropy on the
direction head plus cross-entropy on the magnitude head over non-ok targets (the VLM's two
tokens), plus a smooth-L1 regression of the shift ratio r by an auxiliary training-only head; AdamW with linear
warm-up (5% of steps) and cosine decay. After every epoch the
validation split (held-out annotations) is scored with the Refine3D first-step metrics
(DirAcc, FullAcc); the best epoch's weights are kept, and (decision.calibrate) additive logit
biases fitted on the validation split are folded into the heads (`calibrate`). The run folder gets `decision.pt` and
`run.json` (params, git SHA, data counts, per-epoch history, timings).
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ..actions import ALL_ACTIONS, Action
from ..config import DecisionConfig
from ..errors import DataError
from ..eval.decisions import first_step_metrics
from ..io.atomic import atomic_write_json
from ..provenance import git_revision
from ..render import PAPER_CROP, CropSpec
from .context import CONTEXT_FEATURES
from .data import RenderedSamples, SampleTable, concat_tables, read_samples, split_by_annotation
from .model import STAND_IN_NOTE, Arch, DecisionCNN, count_macs, decode, save_checkpoint
from .scene import SCENE_FEATURES

WARMUP_FRACTION = 0.05


def worker_init(_: int) -> None:
    """One thread per DataLoader worker: the two cores belong to the training process."""
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def make_loader(ds: RenderedSamples, batch: int, shuffle: bool, workers: int, seed: int) -> torch.utils.data.DataLoader:
    gen = torch.Generator().manual_seed(seed)
    return torch.utils.data.DataLoader(
        ds,
        batch_size=batch,
        shuffle=shuffle,
        num_workers=workers,
        generator=gen,
        worker_init_fn=worker_init if workers else None,
        drop_last=False,
    )


def lr_lambda(total_steps: int):
    warm = max(1, int(WARMUP_FRACTION * total_steps))

    def f(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - warm) / max(1, total_steps - warm))))

    return f


def loss_fn(cfg: DecisionConfig):
    ce_dir = nn.CrossEntropyLoss(label_smoothing=cfg.label_smoothing)
    ce_mag = nn.CrossEntropyLoss(ignore_index=-1, label_smoothing=cfg.label_smoothing)

    def f(dir_logits, mag_logits, ratio, d, m, r):
        loss = ce_dir(dir_logits, d) + cfg.ratio_weight * nn.functional.smooth_l1_loss(ratio, r, beta=0.1)
        if (m >= 0).any():
            loss = loss + cfg.magnitude_weight * ce_mag(mag_logits, m)
        return loss

    return f


def train_epoch(model, loader, opt, sched, loss, bar) -> float:
    """One pass; returns the mean training loss."""
    model.train()
    total, n = 0.0, 0
    for x, c, d, m, r in loader:
        value = loss(*model.forward_train(x, c), d, m, r)
        opt.zero_grad(set_to_none=True)
        value.backward()
        opt.step()
        sched.step()
        total, n = total + value.item() * len(x), n + len(x)
        bar.update(len(x))
        bar.set_postfix(loss=f"{total / n:.3f}")
    return total / max(n, 1)


@torch.no_grad()
def predict(model: DecisionCNN, loader) -> tuple[np.ndarray, np.ndarray]:
    """Head logits (N, 3), (N, 3) over a loader, in order."""
    model.eval()
    dirs, mags = [], []
    for x, c, *_ in loader:
        dl, ml = model(x, c)
        dirs.append(dl.numpy())
        mags.append(ml.numpy())
    return np.concatenate(dirs), np.concatenate(mags)


def table_actions(t: SampleTable) -> list[Action]:
    """The target action of every row."""
    lookup = {(int(a.direction), int(a.magnitude)): a for a in ALL_ACTIONS}
    return [lookup[(int(d), int(m))] for d, m in zip(t.direction, t.magnitude)]


def evaluate(model: DecisionCNN, ds: RenderedSamples, loader) -> dict:
    """First-step DirAcc / FullAcc (+ confusion) of the model on a sample set."""
    dl, ml = predict(model, loader)
    return first_step_metrics(decode(dl, ml), table_actions(ds.table))


CALIBRATION_GRID = np.round(np.arange(-2.0, 2.0001, 0.2), 2)


def calibrate(model: DecisionCNN, ds: RenderedSamples, loader) -> dict:
    """Additive logit biases fitted on the validation split and folded into the heads: the
    direction head's (closer, farther) offsets (ok fixed at 0) maximising DirAcc + FullAcc, then
    the magnitude head's (small, large) offsets (medium fixed) maximising FullAcc. A grid search
    (step 0.2 in [-2, 2]); it corrects a systematic lean of the heads, it cannot add skill."""
    dl, ml = predict(model, loader)
    targets = table_actions(ds.table)
    td = np.array([int(a.direction) + 1 for a in targets])  # (N,)
    tm = np.array([int(a.magnitude) for a in targets])  # (N,) -1 for ok

    def score(bd, bm):
        pd = np.argmax(dl + bd, axis=1)
        pm = np.argmax(ml + bm, axis=1)
        full = (pd == td) & ((td == 1) | (pm == tm))
        return float(np.mean(pd == td) + np.mean(full))

    zero = np.zeros(3)
    bd = max(
        ([a, 0.0, b] for a in CALIBRATION_GRID for b in CALIBRATION_GRID),
        key=lambda v: (score(np.array(v), zero), -abs(v[0]) - abs(v[2])),
    )
    bm = max(
        ([a, 0.0, b] for a in CALIBRATION_GRID for b in CALIBRATION_GRID),
        key=lambda v: (score(np.array(bd), np.array(v)), -abs(v[0]) - abs(v[2])),
    )
    before = evaluate(model, ds, loader)
    with torch.no_grad():
        model.direction.bias += torch.tensor(bd, dtype=torch.float32)
        model.magnitude.bias += torch.tensor(bm, dtype=torch.float32)
    after = evaluate(model, ds, loader)
    return {
        "direction_bias": [float(v) for v in bd],
        "magnitude_bias": [float(v) for v in bm],
        "before": {k: before[k] for k in ("DirAcc", "FullAcc")},
        "after": {k: after[k] for k in ("DirAcc", "FullAcc")},
    }


def data_counts(t: SampleTable, idx: np.ndarray) -> dict:
    sub = t.subset(idx)
    return {
        "samples": int(len(sub)),
        "annotations": int(len(np.unique(sub.ann_id))),
        "per_slot": {int(s): int((sub.slot == s).sum()) for s in np.unique(sub.slot)},
    }


def prepare(cfg: DecisionConfig, samples: Path, crops_root: Path | None) -> tuple[SampleTable, np.ndarray, np.ndarray]:
    """Read the table, split by annotation, subsample the training rows (seeded) when asked."""
    table = read_samples(samples, crops_root, cfg.splits)
    if len(table) == 0:
        raise DataError(samples, None, f"no samples of splits {cfg.splits}")
    tr, va = split_by_annotation(table.ann_id, cfg.val_fraction, cfg.seed)
    if len(tr) == 0 or len(va) == 0:
        raise DataError(
            samples, None, f"need at least 2 annotations to split train/val, got {len(np.unique(table.ann_id))}"
        )
    if cfg.max_samples and len(tr) > cfg.max_samples:
        tr = np.sort(np.random.default_rng(cfg.seed).choice(tr, cfg.max_samples, replace=False))
    return table, tr, va


def mix_in(table: SampleTable, tr: np.ndarray, extra: SampleTable, share: float, seed: int):
    """Append extra's rows to table and give them `share` of the len(tr) training rows: a seeded
    (1 - share) subset of tr stays, the rest is drawn from extra's rows with replacement (each
    draw re-rendered with its own augmentation). The epoch length, and so the budget, is unchanged."""
    rng = np.random.default_rng([seed, 1])
    n_extra = int(round(share * len(tr)))
    keep = rng.choice(tr, len(tr) - n_extra, replace=False)
    drawn = len(table) + rng.choice(len(extra), n_extra, replace=True)
    return concat_tables(table, extra), np.sort(np.concatenate([keep, drawn]))


def train_decision(
    cfg: DecisionConfig,
    samples: str | Path,
    out_dir: str | Path,
    crops_root: str | Path | None = None,
    progress: bool = True,
    crop: CropSpec = PAPER_CROP,
    extra: SampleTable | None = None,
    extra_share: float = 0.0,
    checkpoint_extra: dict | None = None,
    scene: bool = False,
) -> dict:
    """Train, keep the best validation epoch, write out_dir/{decision.pt, run.json}; returns run.json.
    `crop` is how the samples' crops were cut (params perturb.crop_size / crop_margin): recorded in
    the checkpoint, so that inference cuts the same crops (refineany3d.render.crop_of). `extra`
    (e.g. real annotations' samples) takes `extra_share` of every epoch's training rows (mix_in);
    validation stays on `samples`' held-out objects, so a twin without `extra` selects alike.
    `checkpoint_extra` joins the checkpoint's metadata (a scene-aware model's fusion calibration);
    `scene` (needs cfg.context) appends the scene inputs to the context (refineany3d.decision.scene)."""
    if scene and not cfg.context:
        raise ValueError("scene inputs need decision.context (the scene numbers join the camera context)")
    t_start = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    samples, out_dir = Path(samples), Path(out_dir)
    table, tr, va = prepare(cfg, samples, Path(crops_root) if crops_root else None)
    if extra is not None and len(extra):
        table, tr = mix_in(table, tr, extra, extra_share, cfg.seed)
    names = context_names(cfg, scene)
    n_ctx = len(names)
    arch = Arch(cfg.input_size, tuple(cfg.width), cfg.hidden, cfg.patch, cfg.coords, cfg.global_pool, n_ctx)
    model = DecisionCNN(arch)
    train_ds = RenderedSamples(table.subset(tr), cfg.input_size, cfg.augment, cfg.seed, cfg.context, scene)
    val_ds = RenderedSamples(table.subset(va), cfg.input_size, context=cfg.context, scene=scene)
    train_dl = make_loader(train_ds, cfg.batch_size, True, cfg.workers, cfg.seed)
    val_dl = make_loader(val_ds, 128, False, cfg.workers, cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_lambda(cfg.epochs * len(train_dl)))
    loss = loss_fn(cfg)
    history, best, best_state = [], None, None
    bar = tqdm(total=cfg.epochs * len(train_ds), desc="train_decision", unit="sample", disable=not progress)
    for epoch in range(cfg.epochs):
        train_ds.set_epoch(epoch)
        t0 = time.perf_counter()
        train_loss = train_epoch(model, train_dl, opt, sched, loss, bar)
        t1 = time.perf_counter()
        val = evaluate(model, val_ds, val_dl)
        history.append(
            {
                "epoch": epoch + 1,
                "train_loss": round(train_loss, 4),
                "val_DirAcc": val["DirAcc"],
                "val_FullAcc": val["FullAcc"],
                "train_s": round(t1 - t0, 1),
                "val_s": round(time.perf_counter() - t1, 1),
            }
        )
        bar.write(
            f"epoch {epoch + 1}/{cfg.epochs}: loss {train_loss:.3f}  val DirAcc {val['DirAcc']:.1f}  "
            f"FullAcc {val['FullAcc']:.1f}  ({t1 - t0:.0f} s)"
        )
        if best is None or val["DirAcc"] + val["FullAcc"] > best["DirAcc"] + best["FullAcc"]:
            best, best_state = {**val, "epoch": epoch + 1}, {k: v.clone() for k, v in model.state_dict().items()}
    bar.close()
    model.load_state_dict(best_state)
    if cfg.calibrate:
        cal = calibrate(model, val_ds, val_dl)
        best = {**best, **evaluate(model, val_ds, val_dl), "calibration": cal}
    run = run_record(cfg, samples, table, tr, va, arch, history, best, time.perf_counter() - t_start)
    run["crop"] = crop.to_dict()
    if extra is not None:
        n_extra = int((tr >= len(table) - len(extra)).sum())
        run["extra"] = {"source": extra.source, "share": extra_share, "train_rows": n_extra}
    save_checkpoint(
        model,
        out_dir / "decision.pt",
        {
            "note": STAND_IN_NOTE,
            "val": {k: best[k] for k in ("DirAcc", "FullAcc")},
            "epoch": best["epoch"],
            "git": run["git"],
            "split": {"splits": list(cfg.splits), "val_fraction": cfg.val_fraction, "seed": cfg.seed},
            "crop": crop.to_dict(),
            "context": names,
            **(checkpoint_extra or {}),
        },
    )
    atomic_write_json(out_dir / "run.json", run, indent=2)
    return run


def context_names(cfg: DecisionConfig, scene: bool = False) -> list[str]:
    """The context features the model reads, in order: the camera's, then (scene) the scene's."""
    return (list(CONTEXT_FEATURES) if cfg.context else []) + (list(SCENE_FEATURES) if scene else [])


def run_record(cfg, samples, table, tr, va, arch, history, best, seconds) -> dict:
    """run.json: what was trained on what, by which code, how it went."""
    return {
        "model": "decision-cnn",
        "note": STAND_IN_NOTE,
        "params": asdict(cfg),
        "git": git_revision(),
        "samples": str(samples),
        "train": data_counts(table, tr),
        "val": data_counts(table, va),
        "arch": arch.to_dict(),
        "parameters": int(sum(p.numel() for p in DecisionCNN(arch).parameters())),
        "macs_per_sample": count_macs(arch),
        "history": history,
        "best": {
            k: best[k]
            for k in ("epoch", "DirAcc", "FullAcc", "n", "confusion_action", "confusion_direction", "calibration")
            if k in best
        },
        "seconds": round(seconds, 1),
        "torch": torch.__version__,
        "threads": cfg.threads,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "timing_note": "wall-clock on a CPU shared with other jobs: noisy",
    }


__all__ = ["evaluate", "git_revision", "predict", "train_decision"]

"""Train the small monocular 3D detector (stages `detect` and `retrain`).

    from refineany3d.detector.train import train_detector
    run = train_detector(cfg, train_files, val_files, "data/omni3d", "models/detector")

Objects come from labelled dataset JSONs (GT, or auto-labels in `retrain`) with their GT 2D boxes
(refineany3d.detector.data); category size priors are the training labels' per-category median
dims (saved in the checkpoint). Every batch jitters the 2D boxes (`box_jitter`), re-warps the
cached crops and recomputes the box-dependent targets. Loss: Laplace NLL of t_depth (its scale
is the confidence), L1 on log-dims, (sin 2a, cos 2a), the down axis and the centre offset.
AdamW, 5% warm-up, cosine decay; the LAST epoch is kept (no model selection on GT, so a
detector trained on auto-labels never peeks at GT); the val split's errors are recorded per
epoch. The run folder gets detector.pt and run.json (params, git SHA, data counts, history).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from ..config import DetectorConfig
from ..errors import DataError
from ..io.atomic import atomic_write_json
from .data import ObjectTable, final_crops, geometric_features, jitter_box, read_objects
from .encoding import Priors, box_targets, encode_targets, fit_priors
from .model import DetectorArch, Mono3DNet, save_detector, split_outputs, to_input

WARMUP = 0.05
LOSS_WEIGHTS = {"depth": 1.0, "dims": 1.0, "rot": 0.5, "down": 0.5, "offset": 1.0}
MIN_LOG_B = -4.0


def expand_globs(patterns: list[str]) -> list[Path]:
    """Sorted files matching the globs (relative to the working directory or absolute)."""
    import glob

    files = sorted({Path(p) for pat in patterns for p in glob.glob(pat)})
    if not files:
        raise DataError(", ".join(patterns), None, "no dataset JSON matches these globs")
    return files


class Batches:
    """Category indices, priors and (labelled tables) static targets of a table; batch assembly."""

    def __init__(self, table: ObjectTable, priors: Priors, cfg: DetectorConfig):
        self.table, self.cfg = table, cfg
        self.cat = np.array([priors.index(c) for c in table.category], dtype=np.int64)  # (N,)
        self.prior = priors.of(self.cat)  # (N, 3)
        labelled = bool(table.boxes) and all(b is not None for b in table.boxes)
        self.targets = encode_targets(table.boxes, table.K, table.box2d, self.prior) if labelled else None

    def batch(self, idx: np.ndarray, rng: np.random.Generator | None) -> tuple[tuple, dict]:
        """Inputs (crop, geom, cat) and targets ({} when unlabelled) of rows idx; rng = jitter the 2D boxes."""
        t = self.table
        box2d = t.box2d[idx] if rng is None else jitter_box(t.box2d[idx], rng, self.cfg.box_jitter, t.image_size[idx])
        crops = final_crops(t, idx, box2d, self.cfg.crop_margin, self.cfg.crop_size)
        geom = geometric_features(box2d, t.K[idx], t.image_size[idx])
        x = (to_input(crops), torch.from_numpy(geom), torch.from_numpy(self.cat[idx]))
        if self.targets is None:
            return x, {}
        bt = box_targets(self.targets["center"][idx], t.K[idx], box2d, self.prior[idx])
        target = {
            k: torch.from_numpy(np.asarray(v, dtype=np.float32))
            for k, v in {**{k: self.targets[k][idx] for k in ("dims", "rot", "down")}, **bt}.items()
        }
        return x, target


def losses(y: torch.Tensor, target: dict) -> dict[str, torch.Tensor]:
    """Per-term mean losses of outputs y (B, 12) against the targets."""
    o = split_outputs(y)
    log_b = o["log_b"].clamp(min=MIN_LOG_B)
    return {
        "depth": ((o["depth"] - target["depth"]).abs() * torch.exp(-log_b) + log_b).mean(),
        "dims": F.smooth_l1_loss(o["dims"], target["dims"], beta=0.05),
        "rot": F.l1_loss(o["rot"], target["rot"]),
        "down": F.l1_loss(F.normalize(o["down"], dim=1), target["down"]),
        "offset": F.smooth_l1_loss(o["offset"], target["offset"], beta=0.05),
    }


def lr_factor(total: int):
    warm = max(1, int(WARMUP * total))
    return (
        lambda s: (s + 1) / warm
        if s < warm
        else 0.5 * (1 + math.cos(math.pi * min(1.0, (s - warm) / max(1, total - warm))))
    )


def train_epoch(model, batches: Batches, order: np.ndarray, opt, sched, rng, bar) -> dict:
    model.train()
    sums, n = {k: 0.0 for k in LOSS_WEIGHTS}, 0
    for i in range(0, len(order), batches.cfg.batch_size):
        idx = order[i : i + batches.cfg.batch_size]
        if len(idx) < 2:  # BatchNorm needs two samples
            continue
        x, target = batches.batch(idx, rng)
        parts = losses(model(*x), target)
        loss = sum(LOSS_WEIGHTS[k] * v for k, v in parts.items())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        for k, v in parts.items():
            sums[k] += v.item() * len(idx)
        n += len(idx)
        bar.update(len(idx))
    return {k: round(v / max(n, 1), 4) for k, v in sums.items()}


@torch.no_grad()
def predict_outputs(model: Mono3DNet, batches: Batches, batch_size: int = 512) -> dict[str, np.ndarray]:
    """Raw outputs of every row (no jitter), as named numpy arrays."""
    model.eval()
    ys = []
    for i in range(0, len(batches.table), batch_size):
        idx = np.arange(i, min(i + batch_size, len(batches.table)))
        x, _ = batches.batch(idx, None)
        ys.append(model(*x).numpy())
    y = np.concatenate(ys) if ys else np.zeros((0, 12), np.float32)
    return split_outputs(y.astype(np.float64))


def error_summary(out: dict[str, np.ndarray], batches: Batches) -> dict:
    """Median relative depth error, dims error and yaw error (deg, mod 180) against the labels."""
    t = batches.targets
    z_err = np.abs(np.exp(out["depth"] - t["depth"]) - 1.0)
    a_pred = 0.5 * np.arctan2(out["rot"][:, 0], out["rot"][:, 1])
    a_gt = 0.5 * np.arctan2(t["rot"][:, 0], t["rot"][:, 1])
    d_yaw = np.degrees(np.abs((a_pred - a_gt + np.pi / 2) % np.pi - np.pi / 2))
    return {
        "n": int(len(z_err)),
        "depth_rel_err_median": round(float(np.median(z_err)), 4) if len(z_err) else None,
        "depth_rel_err_mean": round(float(np.mean(z_err)), 4) if len(z_err) else None,
        "dims_log_err_median": round(float(np.median(np.abs(out["dims"] - t["dims"]))), 4) if len(z_err) else None,
        "yaw_err_deg_median": round(float(np.median(d_yaw)), 2) if len(z_err) else None,
    }


def subsample(n: int, cap: int, seed: int) -> np.ndarray:
    if not cap or n <= cap:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, cap, replace=False))


def load_training_data(cfg: DetectorConfig, train_files: list[Path], val_files: list[Path], image_root: Path):
    """(train table, val table or None, priors)."""
    read = dict(
        mode=cfg.box2d_field,
        crop_size=cfg.crop_size,
        margin=cfg.crop_margin,
        min_px=cfg.min_box_px,
        labelled=True,
        max_truncation=cfg.max_truncation,
    )
    train = read_objects(train_files, image_root, **read)
    train = train.subset(subsample(len(train), cfg.max_train_objects, cfg.seed)) if len(train) else train
    if len(train) < 2:
        raise DataError(", ".join(map(str, train_files)), None, f"{len(train)} usable labelled objects; need >= 2")
    val = read_objects(val_files, image_root, **read) if val_files else None
    priors = fit_priors(train.category, np.array([b.dims for b in train.boxes]))
    return train, val if val is not None and len(val) else None, priors


def train_detector(
    cfg: DetectorConfig,
    train_files: list[Path],
    val_files: list[Path],
    image_root: str | Path,
    out_dir: str | Path,
    progress: bool = True,
    labels: str = "gt",
) -> dict:
    """Train; write out_dir/{detector.pt, run.json}; returns run.json. `labels` names the label
    set (gt / autolabel / refined autolabel) in the records."""
    t0 = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    train, val, priors = load_training_data(cfg, train_files, val_files, Path(image_root))
    arch = DetectorArch(cfg.crop_size, tuple(cfg.width), cfg.embed_dim, cfg.hidden, len(priors.names))
    model = Mono3DNet(arch)
    tb, vb = Batches(train, priors, cfg), Batches(val, priors, cfg) if val is not None else None
    steps = cfg.epochs * math.ceil(len(train) / cfg.batch_size)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_factor(steps))
    rng = np.random.default_rng(cfg.seed)
    history = []
    bar = tqdm(total=cfg.epochs * len(train), desc=f"train detector [{labels}]", unit="obj", disable=not progress)
    for epoch in range(cfg.epochs):
        t_ep = time.perf_counter()
        loss = train_epoch(model, tb, rng.permutation(len(train)), opt, sched, rng, bar)
        rec = {"epoch": epoch + 1, "loss": loss, "train_s": round(time.perf_counter() - t_ep, 1)}
        if vb is not None:
            rec["val"] = error_summary(predict_outputs(model, vb), vb)
        history.append(rec)
        bar.write(
            f"epoch {epoch + 1}/{cfg.epochs}: loss {sum(loss.values()):.3f}"
            + (
                f"  val depth err {rec['val']['depth_rel_err_median']:.3f}"
                f" yaw {rec['val']['yaw_err_deg_median']:.1f} deg"
                if vb is not None
                else ""
            )
            + f" ({rec['train_s']:.0f} s)"
        )
    bar.close()
    run = run_record(cfg, train, val, train_files, val_files, arch, history, labels, time.perf_counter() - t0)
    save_detector(model, priors, Path(out_dir) / "detector.pt", {"labels": labels, "git": run["git"]})
    atomic_write_json(Path(out_dir) / "run.json", run, indent=2)
    return run


def run_record(cfg, train: ObjectTable, val, train_files, val_files, arch, history, labels, seconds) -> dict:
    from ..provenance import git_revision

    return {
        "model": "mono3d-detector",
        "labels": labels,
        "params": asdict(cfg),
        "git": git_revision(),
        "train_files": [str(p) for p in train_files],
        "val_files": [str(p) for p in val_files],
        "train": {"objects": len(train), "rejects": len(train.rejects), "reject_reasons": reason_counts(train.rejects)},
        "val": {"objects": len(val) if val is not None else 0},
        "arch": arch.to_dict(),
        "parameters": int(sum(p.numel() for p in Mono3DNet(arch).parameters())),
        "history": history,
        "final_val": history[-1].get("val") if history else None,
        "seconds": round(seconds, 1),
        "torch": torch.__version__,
        "threads": cfg.threads,
    }


def reason_counts(rejects: list[dict]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in rejects:
        key = r["reason"].split(" (")[0] if "px" not in r["reason"] else "2D box too small"
        key = "truncation above max_truncation" if key.startswith("truncation") else key
        out[key] = out.get(key, 0) + 1
    return out


__all__ = ["Batches", "expand_globs", "losses", "predict_outputs", "train_detector"]

"""Stage `train_real`: does training on real annotations help on real frames? A decision model
trained on the synthetic samples mixed with the real annotations' samples (params
`real_training.sources`, run through the stages `filter_real`, `semantic_filter_real`,
`perturb_real`, `cot_real`, the same code as the synthetic data) against its synthetic-only
twin: same seed, same epochs, same samples per epoch, same synthetic validation objects. Beside
them, each sim-to-real variant (`real_training.variants`: decision.augment overrides such as
sensor noise and JPEG artefacts) is a synthetic-only twin trained at the same budget.

Every twin is scored with the Refine3D protocol (perturbed GT, 9 slots per object, T_max 2) on
the held-out real frames (`real_training.test`, never a training frame) and on a seeded subset of
the synthetic Standard split (so the mix cannot buy real accuracy with synthetic accuracy
unnoticed), beside references on the same real test objects: geometric fitting (handed the GT
2D box) and the pipeline's own full-budget synthetic model. Per seed, the paired object
bootstrap of each twin's DirAcc minus the synthetic twin's gives a 95 % CI; a gain counts only
when every seed shows it.

    python -m stages.train_real --params params.yaml --samples data/samples.parquet --crops data/crops \\
        --real-samples data/real/samples.parquet --real-crops data/real/crops \\
        --reference models/decision.onnx --out models/real_training --metrics metrics/real_training.json

The twins are CNN decision models: the CPU STAND-IN for the VLM, as everywhere in this project.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import Params
from ..decision.data import read_samples
from ..decision.train import train_decision
from ..errors import DataError
from ..io.atomic import atomic_write_json
from ..provenance import git_revision
from .refine3d import TestSet, build_test_set, headline, object_subset, score_backend

BASE = ("synthetic", "mixed")
N_BOOT = 1000


def twin_config(p: Params, seed: int, augment: dict | None = None):
    """The decision params of every twin: the pipeline's model with the experiment's budget (and a
    variant's decision.augment overrides)."""
    rt = p.real_training
    aug = replace(p.decision.augment, **(augment or {}))
    return replace(p.decision, epochs=rt.epochs, max_samples=rt.samples_per_epoch, seed=seed, augment=aug)


def twin_names(p: Params) -> list[str]:
    """synthetic, mixed, then one synthetic-only twin per sim-to-real variant."""
    return list(BASE) + list(p.real_training.variants)


def train_twins(p: Params, paths: dict, seed: int, out_dir: Path, progress: bool) -> dict[str, dict]:
    """Train every twin of one seed -> {twin: run.json}: the synthetic-only model, the mixed one
    (synthetic + real samples) and each variant (synthetic only, its augmentation changed)."""
    cfg = twin_config(p, seed)
    real = read_samples(paths["real_samples"], paths["real_crops"], cfg.splits)
    if len(real) == 0:
        raise DataError(paths["real_samples"], None, f"no real samples of splits {cfg.splits} (run perturb_real)")
    runs = {}
    for twin in twin_names(p):
        extra = real if twin == "mixed" else None
        runs[twin] = train_decision(
            twin_config(p, seed, p.real_training.variants.get(twin)),
            paths["samples"],
            out_dir / f"{twin}_seed{seed}",
            paths["crops"],
            progress=progress,
            crop=p.perturb.crop,
            extra=extra,
            extra_share=p.real_training.real_share,
        )
    return runs


def test_sets(p: Params) -> dict[str, TestSet]:
    """The real test frames and the seeded synthetic Standard subset, perturbed as in Refine3D."""
    rt, r3 = p.real_training, p.refine3d
    real = build_test_set(rt.test, p.filter, p.perturb, r3.seed)
    if not real.samples:
        raise DataError(", ".join(e["dataset"] for e in rt.test), None, f"no real test samples {real.accounting}")
    standard = build_test_set(r3.splits["standard"], p.filter, p.perturb, r3.seed)
    return {"real_test": real, "standard": object_subset(standard, rt.standard_max_objects, r3.seed)}


def object_correct(ts: TestSet, first: list) -> np.ndarray:
    """(O,) per object the share of its samples whose first direction is right (the bootstrap unit)."""
    hit = np.array([a.direction == s.target.direction for a, s in zip(first, ts.samples)], dtype=float)
    obj = np.array([s.obj for s in ts.samples])
    ids = np.unique(obj)
    return np.array([hit[obj == o].mean() for o in ids])


def paired_ci(a: np.ndarray, b: np.ndarray, seed: int) -> dict:
    """Object-bootstrap 95 % CI of mean(b) - mean(a) in DirAcc points (paired: same objects)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), (N_BOOT, len(a)))  # (B, O)
    d = 100.0 * (b[idx].mean(1) - a[idx].mean(1))
    return {
        "delta": round(100.0 * float(b.mean() - a.mean()), 2),
        "lo": round(float(np.percentile(d, 2.5)), 2),
        "hi": round(float(np.percentile(d, 97.5)), 2),
        "objects": int(len(a)),
    }


def score(spec: str, sets: dict[str, TestSet], p: Params) -> tuple[dict, dict]:
    """One backend on every test set -> ({split: headline}, {split: per-object correctness})."""
    from ..refine.backends import make_decider

    heads, per_obj = {}, {}
    for split, ts in sets.items():
        dec = make_decider(spec, threads=p.refine3d.threads, seed=p.refine3d.seed)
        m = score_backend(ts, dec, p.refine3d.t_max, keep_first=True)
        per_obj[split] = object_correct(ts, m.pop("first_actions"))
        heads[split] = headline(m)
    return heads, per_obj


def summarize(rows: dict[str, dict], seeds: list[int], twins: list[str]) -> dict:
    """Mean / min / max over seeds of each twin's DirAcc and FullAcc per split."""
    out: dict = {}
    for twin in twins:
        for split in ("real_test", "standard"):
            for k in ("DirAcc", "FullAcc"):
                vals = [rows[f"{twin}_seed{s}"][split][k] for s in seeds]
                out.setdefault(twin, {}).setdefault(split, {})[k] = {
                    "mean": round(float(np.mean(vals)), 2),
                    "min": round(float(min(vals)), 2),
                    "max": round(float(max(vals)), 2),
                }
    return out


def verdict(paired: dict) -> str:
    """'gain' only when every seed's real-test CI lies above 0; 'loss' when every one lies below."""
    cis = [v["real_test"] for v in paired.values()]
    if all(c["lo"] > 0 for c in cis):
        return "gain on every seed (CI above 0)"
    if all(c["hi"] < 0 for c in cis):
        return "loss on every seed (CI below 0)"
    return "no significant difference on at least one seed"


def run_real_training(p: Params, paths: dict, out_dir: str | Path, metrics: str | Path, progress: bool = True) -> dict:
    """The stage: train the twins per seed, score them and the references, write metrics."""
    t0, out_dir, rt = time.perf_counter(), Path(out_dir), p.real_training
    runs = {}
    for seed in rt.seeds:  # every training first: forking DataLoader workers after onnxruntime started can hang
        for twin, run in train_twins(p, paths, seed, out_dir, progress).items():
            runs[f"{twin}_seed{seed}"] = {k: run.get(k) for k in ("train", "val", "extra", "seconds", "best")}
    sets = test_sets(p)
    rows, per_obj = {}, {}
    refs = ["geometric"] + ([str(paths["reference"])] if paths.get("reference") else [])
    for spec in refs + [str(out_dir / name) for name in runs]:
        name = Path(spec).name if spec.startswith(str(out_dir)) else spec
        rows[name], per_obj[name] = score(spec, sets, p)
        if progress:
            r, s = rows[name]["real_test"], rows[name]["standard"]
            print(
                f"train_real {name:>24}: real test DirAcc {r['DirAcc']:5.1f} FullAcc {r['FullAcc']:5.1f} | "
                f"standard DirAcc {s['DirAcc']:5.1f} FullAcc {s['FullAcc']:5.1f}"
            )
    twins = twin_names(p)
    paired = {
        twin: {
            str(s): {
                split: paired_ci(per_obj[f"synthetic_seed{s}"][split], per_obj[f"{twin}_seed{s}"][split], s)
                for split in sets
            }
            for s in rt.seeds
        }
        for twin in twins[1:]
    }
    result = {
        "experiment": "real_training",
        "note": "CNN decision models (the CPU STAND-IN for the VLM): mixed = synthetic + real annotations' samples "
        f"({rt.real_share:.0%} of every epoch), synthetic = its twin without them, each variant = synthetic only "
        "with its decision.augment overrides (sim-to-real); same budget and seed",
        "budget": {"epochs": rt.epochs, "samples_per_epoch": rt.samples_per_epoch, "real_share": rt.real_share},
        "variants": rt.variants,
        "sources": rt.sources,
        "test": rt.test,
        "accounting": {split: ts.accounting for split, ts in sets.items()},
        "rows": rows,
        "summary": summarize(rows, rt.seeds, twins),
        "paired_minus_synthetic_DirAcc": paired,
        "verdicts": {twin: verdict(per_seed) for twin, per_seed in paired.items()},
        "runs": runs,
        "git": git_revision(),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    atomic_write_json(Path(metrics), result, indent=2)
    return result


def run_twin_splits(
    p: Params, models_dir: str | Path, metrics: str | Path, splits: tuple[str, ...] = ("novel_category", "novel_camera")
) -> dict:
    """Stage `evaluate_real_twins`: the twins of train_real on the other synthetic Refine3D splits
    (seeded subsets of real_training.standard_max_objects objects), each against the synthetic twin
    of its seed, so that a gain on real frames cannot hide a loss there."""
    rt, r3, models_dir = p.real_training, p.refine3d, Path(models_dir)
    names = sorted(d.name for d in models_dir.iterdir() if (d / "decision.pt").is_file())
    rows, per_obj, accounting = {}, {}, {}
    for split in splits:
        ts = build_test_set(r3.splits[split], p.filter, p.perturb, r3.seed)
        ts = object_subset(ts, rt.standard_max_objects, r3.seed)
        accounting[split] = ts.accounting
        for name in names:
            h, o = score(str(models_dir / name), {split: ts}, p)
            rows.setdefault(name, {}).update(h)
            per_obj.setdefault(name, {}).update(o)
    paired = {name.rsplit("_seed", 1)[0]: {} for name in names if not name.startswith("synthetic_seed")}
    for name in names:
        twin, seed = name.rsplit("_seed", 1)
        if twin in paired and f"synthetic_seed{seed}" in per_obj:
            base = per_obj[f"synthetic_seed{seed}"]
            paired[twin][seed] = {sp: paired_ci(base[sp], per_obj[name][sp], int(seed)) for sp in splits}
    result = {
        "experiment": "real_training_synthetic_splits",
        "note": "the train_real twins (CNN STAND-IN for the VLM) on the other synthetic Refine3D splits",
        "accounting": accounting,
        "rows": rows,
        "paired_minus_synthetic_DirAcc": paired,
    }
    atomic_write_json(Path(metrics), result, indent=2)
    return result


__all__ = ["run_real_training", "run_twin_splits", "train_twins"]

"""The paper's ablation table (Table "Ablation studies across three design dimensions") at tiny
scale: stage `evaluate_vlm_ablation` -> metrics/vlm_ablation.json, a table in the report.

Each row changes one design choice of the tiny random-init Qwen3-VL's recipe (vlm, resolved:
the from-scratch recipe for the tiny model) and trains stage 1 + stage 2 on the train split on
one fixed budget (params vlm_ablation: steps, lr, seeds), then scores DirAcc / FullAcc on the same
stratified VAL samples through the inference path (constrained decoding; with the CoT where the
row trains on it). Rows:

    default        factored tokens, semantic init, stage 1, the recipe's CoT and vision settings
    plain_text     actions as plain text (no new tokens)        paper: 75.6 / 55.4
    joint_tokens   one token per action (7)                     paper: 86.8 / 72.5
    init_random    token rows initialised at random             paper: 86.8 / 73.2
    init_anchor    every token row copies "depth"               paper: 87.6 / 74.4
    no_stage1      stage 1 skipped (rows keep their init)       paper: not reported
    no_cot         trained and decoded without the CoT          paper: 84.5 / 70.2
    with_cot       trained (cot_share 1) and decoded with the   paper's default (89.2 / 76.7)
                   CoT (the from-scratch default trains none)
    vision_frozen  stage 2 keeps the vision tower frozen        paper's default (89.2 / 76.7;
                   (the from-scratch default trains it)         "no freeze vision" 82.7 / 69.6)

The paper's default (factored, semantic, stage 1, CoT, vision frozen) scores 89.2 / 76.7. The
tiny from-scratch recipe trains without the CoT (with it, it stays at chance: docs/scaling.md), so
its CoT row is `with_cot`, and `no_cot` is refused there (it would repeat `default`). The
tiny model starts from random weights, so its vision tower has no pretraining to protect: the
orderings that rest on pretraining need not carry over, and the result says which do. An
ordering counts for the tiny model only when every seed shows it.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import VLMAblationConfig, VLMConfig
from ..vlm.pipeline import cot_twin

PAPER = {  # (DirAcc, FullAcc) of the paper's Table "Ablation studies ..." (8B, pretrained)
    "default": (89.2, 76.7),
    "plain_text": (75.6, 55.4),
    "joint_tokens": (86.8, 72.5),
    "init_random": (86.8, 73.2),
    "init_anchor": (87.6, 74.4),
    "no_stage1": None,
    "no_cot": (84.5, 70.2),
    "with_cot": (89.2, 76.7),
    "vision_frozen": (89.2, 76.7),
    "vision_trained": (82.7, 69.6),
}
ORDERINGS = [  # (claim, better row, worse row, metric): the paper's, each checked at tiny scale
    ("factored tokens beat joint tokens (FullAcc)", "default", "joint_tokens", "full_acc"),
    ("joint tokens beat plain text (FullAcc)", "joint_tokens", "plain_text", "full_acc"),
    ("semantic init beats anchor init (FullAcc)", "default", "init_anchor", "full_acc"),
    ("anchor init beats random init (FullAcc)", "init_anchor", "init_random", "full_acc"),
    ("training on the CoT beats no CoT (DirAcc)", "default", "no_cot", "dir_acc"),
    ("training on the CoT beats no CoT (DirAcc)", "with_cot", "default", "dir_acc"),
    ("a frozen vision tower beats a trained one (DirAcc)", "vision_frozen", "default", "dir_acc"),
    ("stage 1 helps (DirAcc; the paper argues it, reports no number)", "default", "no_stage1", "dir_acc"),
]


def row_config(base: VLMConfig, row: str, seed: int, budget: VLMAblationConfig) -> VLMConfig:
    """The resolved recipe with this row's one change, this seed and the ablation's step budget."""
    cfg = base.resolved()
    s1 = replace(cfg.stage1, max_steps=budget.stage1_steps, epochs=100.0)
    s2 = replace(cfg.stage2, max_steps=budget.stage2_steps, epochs=100.0, lr=budget.stage2_lr or cfg.stage2.lr)
    cfg = replace(cfg, seed=seed, eval_max_samples=budget.eval_samples)
    change = {
        "default": {},
        "plain_text": {"token_scheme": "plain"},
        "joint_tokens": {"token_scheme": "joint"},
        "init_random": {"token_init": "random"},
        "init_anchor": {"token_init": "anchor"},
        "no_stage1": {},
        "no_cot": {"use_cot": False, "infer_use_cot": False},
        "with_cot": {},
        "vision_frozen": {},
    }[row]
    check_cot_row(cfg, row)
    s1 = replace(s1, skip=True) if row == "no_stage1" else s1
    s2 = replace(s2, unfreeze_vision=False) if row == "vision_frozen" else s2
    cfg = replace(cfg, **change).with_stages(s1, s2)
    return cot_twin(cfg) if row == "with_cot" else cfg  # the pipeline's CoT twin, on this budget


def check_cot_row(cfg: VLMConfig, row: str) -> None:
    """no_cot needs a recipe that trains on the CoT, with_cot one that does not: else the row is `default`."""
    if row == "no_cot" and not cfg.trains_cot():
        raise ValueError("vlm_ablation row no_cot: the recipe already trains without the CoT (use with_cot)")
    if row == "with_cot" and cfg.trains_cot():
        raise ValueError("vlm_ablation row with_cot: the recipe already trains on the CoT (use no_cot)")


def train_and_score(cfg: VLMConfig, samples, cot, crops, work: Path, val_ids: list[str]) -> dict:
    """Stage 1 + stage 2 into `work`, then DirAcc / FullAcc (%) on the val samples `val_ids`."""
    from ..vlm.data import load_examples
    from ..vlm.evaluate import evaluate_runtime
    from ..vlm.runtime import VLMRuntime
    from ..vlm.tokens import get_scheme
    from ..vlm.train import train_vlm_stage

    scheme = get_scheme(cfg.token_scheme)
    train, counts = load_examples(
        samples, cot if cfg.use_cot else None, scheme, cfg.use_cot, "train", cfg.stage2.cot_share, cfg.seed
    )
    t0 = time.perf_counter()
    corpus = [e.answer for e in train]
    train_vlm_stage(1, cfg, train, counts, crops, work / "s1", corpus=corpus)
    s2 = train_vlm_stage(2, cfg, train, counts, crops, work / "s2", init_dir=work / "s1")
    train_s = time.perf_counter() - t0
    val, _ = load_examples(samples, None, scheme, False, split="val")
    keep = set(val_ids)
    val = [e for e in val if e.sample_id in keep]
    rt = VLMRuntime.load(work / "s2", device="auto", dtype=cfg.dtype, attn=cfg.attn_implementation)
    infer_cot = cfg.infer_use_cot and cfg.trains_cot()  # a model that saw no CoT is decoded without one
    res = evaluate_runtime(rt, val, crops, modes=(infer_cot,), batch_size=cfg.decode_batch_size)
    row = res["with_cot" if infer_cot else "without_cot"]
    return {
        "DirAcc": round(100 * row["dir_acc"], 2),
        "FullAcc": round(100 * row["full_acc"], 2),
        "n": row["n"],
        "steps": s2.get("steps"),
        "loss_last": (s2.get("losses") or [None])[-1],
        "train_s": round(train_s, 1),
        "cot": bool(infer_cot),
        **({"cot_quality": row["cot_quality"]} if "cot_quality" in row else {}),  # is its CoT reasoning
    }


def val_sample_ids(samples, n: int, seed: int = 0) -> list[str]:
    """The same stratified val samples for every row (n = 0: all)."""
    from ..vlm.data import load_examples, stratified_subsample
    from ..vlm.tokens import get_scheme

    val, _ = load_examples(samples, None, get_scheme("factored"), False, split="val")
    if n and len(val) > n:
        val = stratified_subsample(val, n / len(val), seed)
    return [e.sample_id for e in val]


def summarise(runs: dict[str, dict[int, dict]]) -> dict[str, dict]:
    out = {}
    for row, by_seed in runs.items():
        d = np.array([r["DirAcc"] for r in by_seed.values()])
        f = np.array([r["FullAcc"] for r in by_seed.values()])
        out[row] = {
            "DirAcc": round(float(d.mean()), 2),
            "DirAcc_sd": round(float(d.std(ddof=1)), 2) if len(d) > 1 else 0.0,
            "FullAcc": round(float(f.mean()), 2),
            "FullAcc_sd": round(float(f.std(ddof=1)), 2) if len(f) > 1 else 0.0,
            "paper": PAPER.get(row),
            "seeds": {str(s): r for s, r in by_seed.items()},
        }
    return out


def check_orderings(runs: dict[str, dict[int, dict]]) -> list[dict]:
    """Each paper ordering: does the tiny model's mean show it, and does every seed?"""
    key = {"dir_acc": "DirAcc", "full_acc": "FullAcc"}
    out = []
    for claim, better, worse, metric in ORDERINGS:
        if better not in runs or worse not in runs:
            continue
        seeds = sorted(set(runs[better]) & set(runs[worse]))
        diffs = [runs[better][s][key[metric]] - runs[worse][s][key[metric]] for s in seeds]
        out.append(
            {
                "claim": claim,
                "better": better,
                "worse": worse,
                "diff_per_seed": [round(x, 2) for x in diffs],
                "holds_on_mean": bool(np.mean(diffs) > 0),
                "holds_every_seed": bool(diffs) and all(x > 0 for x in diffs),
            }
        )
    return out


def run_ablation(base: VLMConfig, budget: VLMAblationConfig, samples, cot, crops, work: str | Path) -> dict:
    """Every row x seed; returns the metrics record (the model folders are removed as it goes)."""
    from tqdm import tqdm

    from ..vlm import TINY_MODEL_LABEL

    work = Path(work)
    val_ids = val_sample_ids(samples, budget.eval_samples)
    runs: dict[str, dict[int, dict]] = {}
    jobs = [(row, seed) for row in budget.rows for seed in budget.seeds]
    with tqdm(total=len(jobs), desc="vlm ablation", unit="run") as bar:
        for row, seed in jobs:
            folder = work / f"{row}_seed{seed}"
            runs.setdefault(row, {})[seed] = train_and_score(
                row_config(base, row, seed, budget), samples, cot, crops, folder, val_ids
            )
            shutil.rmtree(folder, ignore_errors=True)
            bar.update(1)
            bar.set_postfix_str(f"{row} seed {seed}: DirAcc {runs[row][seed]['DirAcc']}")
    return {
        "label": TINY_MODEL_LABEL if base.model == "tiny" else "",
        "recipe": base.recipe_name(),
        "budget": {
            "stage1_steps": budget.stage1_steps,
            "stage2_steps": budget.stage2_steps,
            "stage2_lr": budget.stage2_lr or base.resolved().stage2.lr,
            "batch_size": base.batch_size,
            "seeds": list(budget.seeds),
            "val_samples": len(val_ids),
        },
        "rows": summarise(runs),
        "orderings": check_orderings(runs),
    }


__all__ = ["ORDERINGS", "PAPER", "check_orderings", "row_config", "run_ablation", "summarise"]

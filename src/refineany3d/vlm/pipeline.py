"""The VLM's DVC stages as library functions (the stage modules are thin CLIs over these).

    run_train_stage(1, ...)  train_stage1: samples + cot -> models/stage1/  (+ metrics/vlm_stage1.json)
    run_train_stage(2, ...)  train_stage2: stage1 -> models/stage2/          (+ metrics/vlm_stage2.json:
                             losses, samples/s, and DirAcc / FullAcc / ms per object on the val
                             split with and without the CoT)
    run_export(...)          export_vlm:   stage2 -> models/refiner/         (+ metrics/vlm_export.json)

Under torchrun / accelerate launch every process runs the training; only the main process
evaluates and writes metrics.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..config import VLMConfig
from ..io.atomic import atomic_write_json
from .data import load_examples
from .tokens import get_scheme


def is_main_process() -> bool:
    import os

    return int(os.environ.get("RANK", "0")) == 0


def run_train_stage(
    stage: int,
    cfg: VLMConfig,
    samples: str | Path,
    cot: str | Path | None,
    crops: str | Path,
    out: str | Path,
    init: str | Path | None = None,
    metrics: str | Path | None = None,
    keep_state: bool = False,
) -> dict:
    """Train one stage on the train split; stage 2 also evaluates on the val split."""
    from .train import train_vlm_stage

    set_threads(cfg)
    scheme = get_scheme(cfg.token_scheme)
    share = cfg.resolved().stage2.cot_share if stage == 2 else 1.0  # the recipe's Stage 2 mix
    examples, counts = load_examples(
        samples, cot if cfg.use_cot else None, scheme, cfg.use_cot, split="train", cot_share=share, seed=cfg.seed
    )
    corpus = [e.answer for e in examples] if stage == 1 else ()
    info = train_vlm_stage(
        stage, cfg, examples, counts, crops, out, init_dir=init, corpus=corpus, keep_state=keep_state
    )
    summary = stage_metrics(info)
    if stage == 2 and is_main_process():
        summary["eval"] = evaluate_split(cfg, samples, cot, crops, out, "val")
    if metrics and is_main_process():
        atomic_write_json(metrics, summary, indent=1)
    return summary


def set_threads(cfg: VLMConfig) -> None:
    import torch

    if cfg.cpu_threads and not torch.cuda.is_available():
        torch.set_num_threads(cfg.cpu_threads)


def cot_twin(cfg: VLMConfig) -> VLMConfig:
    """The recipe's CoT variant (issue 14; stages train_stage2_cot, export_vlm_cot): the same model, data,
    lr and steps, but every Stage 2 sample is its CoT followed by the Action line (cot_share 1), and the
    exported refiner generates the CoT before the action tokens."""
    r = cfg.resolved()
    twin = replace(r, use_cot=True, infer_use_cot=True)
    return twin.with_stages(r.stage1, replace(r.stage2, cot_share=1.0))


VARIANTS = {"recipe": lambda cfg: cfg, "cot": cot_twin}


def stage_metrics(info: dict) -> dict:
    losses = info.get("losses") or []
    return {
        "label": info.get("label", ""),
        "stage": info["stage"],
        "recipe": info.get("recipe", ""),
        "steps": info.get("steps", 0),
        "samples_used": info.get("data", {}).get("used", 0),
        "data": info.get("data", {}),
        "loss_first": losses[0] if losses else None,
        "loss_last": losses[-1] if losses else None,
        "samples_per_s": info.get("samples_per_s", 0.0),
        "lr": info.get("spec", {}).get("lr"),
        "train_s": round(info.get("wall_s", 0.0), 1),
        "world_size": info.get("world_size", 1),
        "skipped": info.get("skipped", ""),
    }


def evaluate_split(cfg: VLMConfig, samples, cot, crops, model_dir, split: str) -> dict:
    """DirAcc / FullAcc with and without CoT on up to eval_max_samples of a split (stratified)."""
    from .data import stratified_subsample
    from .evaluate import evaluate_runtime
    from .runtime import VLMRuntime

    scheme = get_scheme(cfg.token_scheme)
    examples, counts = load_examples(samples, None, scheme, False, split=split)
    if not examples:
        return {"skipped": f"no samples in split {split!r}", **counts}
    if cfg.eval_max_samples and len(examples) > cfg.eval_max_samples:
        examples = stratified_subsample(examples, cfg.eval_max_samples / len(examples), cfg.seed)
    rt = VLMRuntime.load(model_dir, device="auto", dtype=cfg.dtype, attn=cfg.attn_implementation)
    res = evaluate_runtime(rt, examples, crops, max_cot_tokens=cfg.max_cot_tokens, batch_size=cfg.decode_batch_size)
    return {"split": split, **res}


def run_export(
    cfg: VLMConfig, model_dir: str | Path, out: str | Path, t_max: int, metrics: str | Path | None = None
) -> dict:
    from .export import export_refiner

    set_threads(cfg)
    res = export_refiner(model_dir, out, t_max, cfg.export_dtype, cfg.max_cot_tokens, cfg.infer_use_cot)
    if metrics:
        atomic_write_json(metrics, {"label": res["contract"]["label"], "out": str(out), **res}, indent=1)
    return res

"""Two-stage training of the VLM (paper App. "Two-Stage Training Protocol").

Stage 1 (action-token warm-up): the whole model is frozen; only the new token rows train. They
train as two small deltas (`RowDelta`, n_new x hidden each for embed_tokens and the untied
lm_head) added by forward hooks: exactly the same function and gradients as training the rows
of the full matrices with the other rows' gradients masked (probe notes §4), but without full
V x H gradients and AdamW moments (about 12 GB for Qwen3-VL-8B), and weight decay can only touch
the deltas. At the end the deltas are merged into the rows; every other tensor, and every other
row, is bit-identical to the initialised model (tests check it). AdamW, lr 5e-3, cosine, 5 %
warm-up, 1 epoch on a stratified subsample.

Stage 2 (joint fine-tuning): every LLM tensor (embed_tokens and lm_head included, so the token
rows keep training) trains; the vision tower (patch embed, blocks, merger, deepstack mergers)
stays frozen unless `unfreeze_vision` (the ablation). AdamW, lr 1e-5, cosine, 3 % warm-up, grad
clip 1.0, 1 epoch.

Both stages run under `accelerate` (one process, `torchrun`, or `accelerate launch` with the
DeepSpeed ZeRO-3 config in configs/): bf16 autocast over fp32 master weights and FlashAttention-2
on CUDA, fp32 + SDPA on CPU, gradient accumulation, optional gradient checkpointing. A
resumable state (model, optimizer, scheduler, RNG, step) is saved every `checkpoint_every` steps
in `<out>.work/`; a rerun with the same fingerprint (config, data, init) resumes from it. The
finished folder is assembled in the work dir and swapped into place, so `<out>` is either the
previous result or the complete new one.

    python -m stages.train_stage1 --params params.yaml ...            (one process)
    torchrun --nproc_per_node 8 -m stages.train_stage2 ...             (DDP)
    accelerate launch --config_file configs/accelerate_zero3.yaml -m stages.train_stage2 ...
"""

from __future__ import annotations

import json
import math
import shutil
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from ..config import VLMConfig
from . import TINY_MODEL_LABEL
from .builder import build_tiny, is_tiny, load_vlm, resolve_attention, save_vlm, set_generation_ids
from .data import Encoder, VLMDataset, VLMExample, collate, stratified_subsample
from .prompt import prompt_text
from .runinfo import fingerprint, read_run_info, write_run_info
from .tokens import ActionVocab, add_action_tokens, embeddings_tied, get_scheme, resolve_vocab

DELTA_MODULE = "refineany3d_row_delta"
COMMON_KEYS = (
    "model",
    "recipe",
    "from_scratch",
    "token_scheme",
    "use_cot",
    "max_pixels",
    "batch_size",
    "grad_accum",
    "seed",
    "gradient_checkpointing",
    "dtype",
    "attn_implementation",
    "checkpoint_every",
    "cpu_threads",
    "data_workers",
)
STAGE_KEYS = {
    1: COMMON_KEYS + ("tiny", "token_init", "anchor_word", "stage1"),
    2: COMMON_KEYS + ("stage2", "max_cot_tokens", "decode_batch_size", "eval_max_samples"),
}
"""The vlm params each stage reads (= its dvc.yaml params list): run.json and the fingerprint hold only these."""
STATE_FILE = "state.json"


@dataclass(frozen=True)
class StageSpec:
    """The hyper-parameters of one stage (from VLMConfig.stage1 / stage2)."""

    stage: int
    lr: float
    warmup: float
    epochs: float
    subsample: float
    weight_decay: float
    grad_clip: float
    max_steps: int
    unfreeze_vision: bool = False
    skip: bool = False

    @classmethod
    def from_config(cls, cfg: VLMConfig, stage: int) -> StageSpec:
        s = cfg.stage1 if stage == 1 else cfg.stage2
        return cls(
            stage,
            s.lr,
            s.warmup,
            s.epochs,
            s.subsample,
            s.weight_decay,
            s.grad_clip,
            s.max_steps,
            bool(getattr(s, "unfreeze_vision", False)),
            bool(getattr(s, "skip", False)),
        )


class RowDelta(nn.Module):
    """Trainable offsets of the new token rows, applied by hooks on embed_tokens and lm_head."""

    def __init__(self, ids: Sequence[int], n_rows: int, hidden: int, tied: bool) -> None:
        super().__init__()
        lut = torch.full((n_rows,), -1, dtype=torch.long)
        lut[list(ids)] = torch.arange(len(ids))
        self.register_buffer("ids", torch.tensor(list(ids), dtype=torch.long), persistent=True)
        self.register_buffer("lut", lut, persistent=True)
        self.delta_in = nn.Parameter(torch.zeros(len(ids), hidden))
        self.delta_out = None if tied else nn.Parameter(torch.zeros(len(ids), hidden))
        self.handles: list = []

    def out_delta(self) -> torch.Tensor:
        return self.delta_in if self.delta_out is None else self.delta_out

    def attach(self, model) -> None:
        self.handles = [
            model.get_input_embeddings().register_forward_hook(self.embed_hook),
            model.get_output_embeddings().register_forward_hook(self.head_hook),
        ]

    def detach(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles = []

    def embed_hook(self, module, args, output):
        idx = self.lut[args[0]]  # (B, T), -1 where the id is not a new token
        add = self.delta_in[idx.clamp(min=0)] * (idx >= 0).unsqueeze(-1)  # (B, T, H)
        return output + add.to(output.dtype)

    def head_hook(self, module, args, output):
        h = args[0]  # (B, t, H)
        return output.index_add(-1, self.ids, (h.to(self.delta_in.dtype) @ self.out_delta().T).to(output.dtype))


def visual_module(model) -> nn.Module:
    inner = getattr(model, "model", model)
    return inner.visual if hasattr(inner, "visual") else model.visual


def setup_stage1(model, vocab: ActionVocab) -> RowDelta:
    """Freeze everything; attach a RowDelta (a submodule, so DDP/DeepSpeed see its parameters)."""
    model.requires_grad_(False)
    emb = model.get_input_embeddings().weight
    delta = RowDelta(vocab.new_ids, emb.shape[0], emb.shape[1], embeddings_tied(model)).to(emb.device)
    model.add_module(DELTA_MODULE, delta)
    delta.attach(model)
    return delta


def setup_stage2(model, unfreeze_vision: bool) -> None:
    """Everything trains except the vision tower (unless unfreeze_vision)."""
    model.requires_grad_(True)
    if not unfreeze_vision:
        visual_module(model).requires_grad_(False)


def merge_row_delta(state_dict: dict, delta: RowDelta, model) -> dict:
    """Add the trained deltas into the new rows of a (gathered) state dict; drop the delta tensors."""
    names = {id(m): n for n, m in model.named_modules()}
    emb_key = names[id(model.get_input_embeddings())] + ".weight"
    head_key = names[id(model.get_output_embeddings())] + ".weight"
    sd = {k: v for k, v in state_dict.items() if not k.startswith(DELTA_MODULE + ".")}
    d_in = state_dict[f"{DELTA_MODULE}.delta_in"]
    ids = delta.ids.cpu()
    sd[emb_key] = sd[emb_key].clone()
    sd[emb_key][ids] += d_in.to(sd[emb_key].dtype).to(sd[emb_key].device)
    if delta.delta_out is not None and head_key in sd:
        d_out = state_dict[f"{DELTA_MODULE}.delta_out"]
        sd[head_key] = sd[head_key].clone()
        sd[head_key][ids] += d_out.to(sd[head_key].dtype).to(sd[head_key].device)
    elif head_key in sd and head_key != emb_key:
        sd[head_key] = sd[emb_key]  # tied: one matrix
    return sd


def trainable_parameters(model) -> list[nn.Parameter]:
    return [p for p in model.parameters() if p.requires_grad]


def count_parameters(model) -> dict:
    """Total and trainable elements (ZeRO-3 partitioned parameters report their full ds_numel)."""
    params = list(model.parameters())
    n = [getattr(p, "ds_numel", p.numel()) for p in params]
    return {"total": sum(n), "trainable": sum(k for k, p in zip(n, params) if p.requires_grad)}


def cosine_lambda(warmup_steps: int, total_steps: int):
    """Linear warm-up to the peak, then cosine decay to 0 (transformers' cosine schedule)."""

    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / max(1, warmup_steps)
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))

    return f


def recipe_table(cfg: VLMConfig) -> dict:
    """{"paper": ..., "from_scratch": ...}: each recipe's stage1 / stage2 / max_pixels (for run.json)."""
    paper = {"max_pixels": cfg.max_pixels, "stage1": asdict(cfg.stage1), "stage2": asdict(cfg.stage2)}
    return {"paper": paper, "from_scratch": asdict(cfg.from_scratch)}


def stage_params(cfg: VLMConfig, stage: int) -> dict:
    full = asdict(cfg)
    return {k: full[k] for k in STAGE_KEYS[stage]}


def check_init_scheme(cfg: VLMConfig, init: Path) -> None:
    """Stage 2 must use the scheme its stage-1 folder was trained with."""
    saved = read_run_info(init).get("scheme")
    if saved and saved != cfg.token_scheme:
        raise ValueError(f"{init}: trained with token scheme {saved!r}, but vlm.token_scheme is {cfg.token_scheme!r}")


def make_accelerator(cfg: VLMConfig, spec: StageSpec):
    """Accelerator for this process (plain, DDP under torchrun, DeepSpeed under accelerate launch)."""
    import os

    from accelerate import Accelerator
    from accelerate.utils import DataLoaderConfiguration

    # DeepSpeed clips inside its engine: its "auto" gradient_clipping must be this stage's value
    os.environ["ACCELERATE_GRADIENT_CLIPPING"] = str(float(spec.grad_clip))
    cuda = torch.cuda.is_available()
    mixed = "bf16" if cuda and cfg.dtype in ("auto", "bfloat16") else "no"
    return Accelerator(
        cpu=not cuda,
        mixed_precision=mixed,
        gradient_accumulation_steps=cfg.grad_accum,
        # accelerate's seedable sampler draws its order from data_seed, else from torch's GLOBAL initial
        # seed, which a Stage-2 process (it builds no tiny model, so nothing calls torch.manual_seed)
        # leaves random: without data_seed the order, and so the model, changed from run to run
        dataloader_config=DataLoaderConfiguration(use_seedable_sampler=True, data_seed=cfg.seed),
    )


def prepare_base(cfg: VLMConfig, work: Path, corpus: Sequence[str], acc) -> Path:
    """The base checkpoint folder: cfg.model, or the tiny model built (once, on the main process) in work."""
    if cfg.model != "tiny":
        return Path(cfg.model)
    base = work / "base_tiny"
    if acc.is_main_process:  # rebuilt every run (deterministic, ~1 s): never a stale base from other sizes
        shutil.rmtree(base, ignore_errors=True)
        build_tiny(base, cfg.tiny, extra_corpus=corpus, seed=cfg.seed)
    acc.wait_for_everyone()
    return base


def load_for_stage(stage: int, cfg: VLMConfig, init: Path, device: str) -> tuple:
    """(model, processor, vocab, token_info) ready for the stage (fp32 master weights)."""
    attn = resolve_attention(cfg.attn_implementation, "cuda" if torch.cuda.is_available() else "cpu")
    model, processor = load_vlm(init, dtype="float32", device=device, attn=attn)
    scheme = get_scheme(cfg.token_scheme)
    if stage == 1:
        info = add_action_tokens(model, processor.tokenizer, scheme, cfg.token_init, cfg.seed, cfg.anchor_word)
    else:
        info = read_run_info(init).get("tokens", {})
    return model, processor, resolve_vocab(processor.tokenizer, scheme), info


def train_vlm_stage(
    stage: int,
    cfg: VLMConfig,
    examples: Sequence[VLMExample],
    counts: dict,
    crops_dir: str | Path,
    out_dir: str | Path,
    init_dir: str | Path | None = None,
    corpus: Sequence[str] = (),
    keep_state: bool = False,
) -> dict:
    """Run one stage and write `out_dir` (HF folder + run.json). Returns the run summary.

    The recipe is resolved first (`VLMConfig.resolved`: from_scratch for the tiny model unless
    vlm.recipe says otherwise); run.json records the chosen one and both recipes' values."""
    recipes, cfg = recipe_table(cfg), cfg.resolved()
    spec, out = StageSpec.from_config(cfg, stage), Path(out_dir)
    work = out.with_name(out.name + ".work")
    acc = make_accelerator(cfg, spec)
    vision = "trained" if stage == 2 and spec.unfreeze_vision else "frozen"
    acc.print(f"vlm stage {stage}: {cfg.recipe} recipe, lr {spec.lr}, max_pixels {cfg.max_pixels}, vision {vision}")
    init = prepare_base(cfg, work, corpus, acc) if stage == 1 else Path(init_dir)
    if stage == 2:
        check_init_scheme(cfg, init)
    # under DeepSpeed the weights stay on the CPU until the engine partitions them (ZeRO-3)
    device = "cpu" if acc.distributed_type.name == "DEEPSPEED" else str(acc.device)
    model, processor, vocab, token_info = load_for_stage(stage, cfg, init, device)
    scheme = get_scheme(cfg.token_scheme)
    if stage == 1 and (spec.skip or not vocab.new_ids):
        why = SKIP_REASONS["ablation" if vocab.new_ids else "plain"]
        return finish_without_training(cfg, spec, model, processor, init, out, work, counts, acc, why, token_info)
    chosen = stratified_subsample(examples, spec.subsample, cfg.seed)
    if not chosen:
        raise ValueError(f"stage {stage}: no training examples ({counts})")
    delta = setup_stage1(model, vocab) if stage == 1 else None
    if stage == 2:
        setup_stage2(model, spec.unfreeze_vision)
    if cfg.gradient_checkpointing:
        model.activation_checkpointing_enable(activation_checkpointing_kwargs={"use_reentrant": False})
        model.config.use_cache = False
    encoder = Encoder(processor, scheme, cfg.max_pixels)
    params = stage_params(cfg, stage)
    fp = fingerprint(asdict(spec), params, [e.sample_id for e in chosen], str(init), acc.num_processes)
    result = run_loop(acc, model, spec, cfg, VLMDataset(chosen, crops_dir, encoder), processor, work, fp)
    tiny = cfg.model == "tiny" or is_tiny(init) or bool(read_run_info(init).get("label"))
    info = {
        "label": TINY_MODEL_LABEL if tiny else "",
        "stage": stage,
        "spec": asdict(spec),
        "params": params,
        "recipe": cfg.recipe,
        "recipes": recipes,
        "init": str(init),
        "fingerprint": fp,
        "tokens": token_info or {},
        "vocab": asdict(vocab),
        "scheme": scheme.name,
        "instruction": scheme.instruction,
        "prompt_template": prompt_text(processor, scheme.instruction),
        "image_side": encoder.side,
        "data": {**counts, "used": len(chosen)},
        "parameters": count_parameters(model),
        "gradient_checkpointing_active": bool(getattr(model, "is_activation_checkpointing", False)),
        **result,
    }
    save_final(acc, model, processor, delta, out, work, info, cfg, keep_state)
    return info


def run_loop(acc, model, spec: StageSpec, cfg: VLMConfig, dataset: VLMDataset, processor, work: Path, fp: str) -> dict:
    """The optimisation loop with accumulation, clipping, cosine schedule, checkpoints and resume."""
    pad_id = processor.tokenizer.pad_token_id
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=cfg.batch_size,
        shuffle=True,
        collate_fn=partial(collate, pad_id=pad_id),
        num_workers=cfg.data_workers,
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    params = trainable_parameters(model)
    opt = torch.optim.AdamW(params, lr=spec.lr, weight_decay=spec.weight_decay)
    model, opt, loader = acc.prepare(model, opt, loader)
    per_epoch = math.ceil(len(loader) / cfg.grad_accum)  # accelerate syncs at the end of each epoch
    total = max(1, math.ceil(spec.epochs * per_epoch))
    total = min(total, spec.max_steps) if spec.max_steps else total
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_lambda(int(round(spec.warmup * total)), total))
    state = resume_state(acc, work, fp, sched)
    step, losses, samples, t0 = state["step"], state["losses"], 0, time.perf_counter()
    bar = tqdm(total=total, initial=step, desc=f"vlm stage {spec.stage}", disable=not acc.is_main_process)
    model.train()
    while step < total:
        epoch, in_epoch = divmod(step, per_epoch)
        skip = in_epoch * cfg.grad_accum
        loader.set_epoch(epoch)
        batches = acc.skip_first_batches(loader, skip) if skip else loader
        for batch in batches:
            loss = train_micro_step(acc, model, opt, batch, params, spec.grad_clip)
            samples += batch["input_ids"].shape[0] * acc.num_processes
            if not acc.sync_gradients:
                continue
            sched.step()
            step += 1
            losses.append(float(acc.reduce(loss.detach(), "mean")))
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.3f}", lr=f"{sched.get_last_lr()[0]:.2e}")
            if cfg.checkpoint_every and step % cfg.checkpoint_every == 0 and step < total:
                save_state(acc, work, fp, step, losses)
            if step >= total:
                break
    bar.close()
    wall = time.perf_counter() - t0
    return {
        "steps": step,
        "total_steps": total,
        "losses": losses,
        "resumed_from_step": state["step"],
        "world_size": acc.num_processes,
        "replica_max_abs_diff": replica_diff(acc, params),
        "device": str(acc.device),
        "mixed_precision": acc.mixed_precision,
        "wall_s": wall,
        "samples_per_s": samples / wall if wall > 0 else 0.0,
        "effective_batch": cfg.batch_size * cfg.grad_accum * acc.num_processes,
    }


def replica_diff(acc, params) -> float | None:
    """Max |difference| of per-tensor sums between the processes' trainable weights (0 = in sync);
    None for one process or sharded (ZeRO-3) parameters."""
    if acc.num_processes == 1 or acc.distributed_type.name == "DEEPSPEED":
        return None
    sums = torch.stack([p.detach().double().sum() for p in params]).to(acc.device)  # (n_params,)
    every = acc.gather(sums.unsqueeze(0))  # (world, n_params)
    return float((every - every[0]).abs().max())


def train_micro_step(acc, model, opt, batch: dict, params, grad_clip: float) -> torch.Tensor:
    """One forward/backward; the optimiser steps only when accumulation is complete."""
    with acc.accumulate(model):
        loss = model(**batch).loss
        acc.backward(loss)
        if acc.sync_gradients and grad_clip > 0:
            acc.clip_grad_norm_(params, grad_clip)
        opt.step()
        opt.zero_grad(set_to_none=True)
    return loss


def save_state(acc, work: Path, fp: str, step: int, losses: list[float]) -> None:
    """Resumable state (accelerate: model, optimizer, RNG) + step, written before state.json."""
    acc.save_state(str(work / "state"))
    if acc.is_main_process:
        from ..io.atomic import atomic_write_json

        atomic_write_json(work / STATE_FILE, {"fingerprint": fp, "step": step, "losses": losses})
    acc.wait_for_everyone()


def resume_state(acc, work: Path, fp: str, sched) -> dict:
    """Load the saved state when its fingerprint matches this run; else start at step 0."""
    path = work / STATE_FILE
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("fingerprint") == fp and (work / "state").is_dir():
            acc.load_state(str(work / "state"))
            with warnings.catch_warnings():  # fast-forwarding the schedule before any optimiser step
                warnings.simplefilter("ignore", UserWarning)
                for _ in range(saved["step"]):
                    sched.step()
            acc.print(f"vlm: resuming at step {saved['step']} from {work / 'state'}")
            return {"step": int(saved["step"]), "losses": list(saved["losses"])}
        acc.print(f"vlm: ignoring a saved state with another fingerprint in {work}")
    return {"step": 0, "losses": []}


def save_final(
    acc, model, processor, delta: RowDelta | None, out: Path, work: Path, info: dict, cfg: VLMConfig, keep_state: bool
) -> None:
    """Gather the weights, merge the row deltas, write the HF folder + run.json, swap it into `out`."""
    acc.wait_for_everyone()
    state_dict = acc.get_state_dict(model)
    unwrapped = acc.unwrap_model(model)
    if acc.is_main_process:
        if delta is not None:
            state_dict = merge_row_delta(state_dict, delta, unwrapped)
            delta.detach()
            delattr(unwrapped, DELTA_MODULE)
        if cfg.gradient_checkpointing:
            unwrapped.activation_checkpointing_disable()
            unwrapped.config.use_cache = True
        final = work / "final"
        shutil.rmtree(final, ignore_errors=True)
        set_generation_ids(unwrapped, processor.tokenizer)
        unwrapped.save_pretrained(final, state_dict=state_dict, safe_serialization=True)
        processor.save_pretrained(final)
        if (work / "base_tiny").is_dir():
            shutil.copytree(work / "base_tiny", final / "base_tiny")
        write_run_info(final, info)
        swap_into(final, out)
        if not keep_state:
            shutil.rmtree(work, ignore_errors=True)
        losses = info.get("losses") or [float("nan")]
        print(
            f"vlm stage {info['stage']}: {info['steps']} steps on {info['data']['used']} samples, loss "
            f"{losses[0]:.3f} -> {losses[-1]:.3f}, {info['samples_per_s']:.1f} samples/s -> {out}"
            + (f"  [{info['label']}]" if info["label"] else "")
        )
    acc.wait_for_everyone()


def swap_into(src: Path, dst: Path) -> None:
    """Replace dst by src with renames (dst is the old folder or the new one, never half)."""
    old = dst.with_name(dst.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if dst.exists():
        dst.rename(old)
    src.rename(dst)
    shutil.rmtree(old, ignore_errors=True)


SKIP_REASONS = {
    "plain": "the plain-text scheme adds no tokens: stage 1 has nothing to train",
    "ablation": "vlm.stage1.skip (the 'No Stage 1' ablation): the new rows keep their initialisation",
}


def finish_without_training(cfg, spec, model, processor, init, out, work, counts, acc, why, tokens) -> dict:
    """Stage 1 without training (the plain-text scheme, or skipped): the folder is the base with the
    new token rows as initialised."""
    info = {
        "label": TINY_MODEL_LABEL if cfg.model == "tiny" else "",
        "stage": 1,
        "spec": asdict(spec),
        "params": stage_params(cfg, 1),
        "scheme": cfg.token_scheme,
        "init": str(init),
        "tokens": tokens or {},
        "steps": 0,
        "data": {**counts, "used": 0},
        "skipped": why,
        "losses": [],
        "samples_per_s": 0.0,
    }
    if acc.is_main_process:
        final = work / "final"
        shutil.rmtree(final, ignore_errors=True)
        set_generation_ids(model, processor.tokenizer)
        save_vlm(model, processor, final)
        write_run_info(final, info)
        swap_into(final, out)
        shutil.rmtree(work, ignore_errors=True)
        print(f"vlm stage 1: skipped ({info['skipped']}) -> {out}")
    acc.wait_for_everyone()
    return info

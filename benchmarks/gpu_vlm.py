"""VLM on an accelerator: Stage-2 step time + MFU of a random Qwen3-VL of the 8B's real shape (or a
mid-size one), and batched constrained-decode latency per object with and without the CoT, against
the paper's 320 ms per call. One JSON line, also written to metrics/bench_gpu_vlm.json; finishes
well inside 10 minutes on one H100/H200.

Without a CUDA device it prints {"benchmark": "gpu_vlm", "skipped": "..."} and exits 0.
`--cpu-smoke` runs the same code with the tiny config on the CPU (to check the script, not a result).

`--shape 8b` (the default) is Qwen3-VL-8B's shape (LLM hidden 4096 x 36 layers, GQA 32/8 heads, MLP
12288, the real 151936-row vocabulary; vision 27 blocks x 1152, deepstack at 8 / 16 / 24; 8.7 B
parameters); `--shape mid` a ~1.5 B one (hidden 2048 x 16, vision 12 x 1024). Both are random-init:
the timing shows the code path's efficiency on the card, not the paper's accuracy. One card cannot
hold the 8B's fp32 master weights, gradients and AdamW states (~130 GB for its 8.2 B trainable
parameters; the paper shards them over 8 GPUs), so the 8B shape trains in pure bf16 (weights,
gradients and AdamW states, ~67 GB) and the mid shape with fp32 master weights under bf16 autocast
(`--precision`).
Stage 2 = vision frozen, LLM + embeddings train, SDPA (FlashAttention-2 when flash-attn is installed),
batch of real samples (336 render -> 320, ~250 tokens with CoT). FLOPs per step are counted with
torch.utils.flop_counter on one step; MFU = FLOPs / (step time x the card's dense bf16 peak).

    .venv/bin/python benchmarks/gpu_vlm.py [--shape 8b|mid] [--precision auto|bf16|amp] [--batch 8] [--steps 10]
        [--decode-batch 16] [--cot-tokens 96]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("HF_HUB_OFFLINE", "1")
import torch  # noqa: E402

from refineany3d.io.atomic import atomic_write_json  # noqa: E402

PEAK_BF16 = {"H200": 989e12, "H100": 989e12, "A100": 312e12, "L40S": 362e12, "A10": 125e12}
MID = SimpleNamespace(
    vocab_size=2000,
    reserved_rows=64,
    pad_vocab_to=64,
    hidden_size=2048,
    intermediate_size=5632,
    num_layers=16,
    num_heads=16,
    num_kv_heads=8,
    vision_depth=12,
    vision_hidden_size=1024,
    vision_intermediate_size=4096,
    vision_num_heads=16,
    tie_embeddings=False,
)
QWEN3_VL_8B = SimpleNamespace(  # Qwen3-VL-8B-Instruct's config.json shape
    vocab_size=2000,
    reserved_rows=64,
    pad_vocab_to=64,
    hidden_size=4096,
    intermediate_size=12288,
    num_layers=36,
    num_heads=32,
    num_kv_heads=8,
    vision_depth=27,
    vision_hidden_size=1152,
    vision_intermediate_size=4304,
    vision_num_heads=16,
    tie_embeddings=False,
    deepstack_visual_indexes=[8, 16, 24],
    num_position_embeddings=2304,
)
SHAPES = {"8b": QWEN3_VL_8B, "mid": MID}
PAPER_MS_PER_CALL = 320.0  # the paper's 8B refinement call (one object, one step)
REAL_VOCAB_ROWS = 151936


def peak_flops(name: str) -> float | None:
    for key, value in PEAK_BF16.items():
        if key in name:
            return value
    return None


def build_model(sizes, device: str, real_vocab: bool, dtype: torch.dtype = torch.float32):
    """A random Qwen3-VL on the device (initialised there, in `dtype`), with the action tokens, + processor."""
    from transformers.models.qwen3_vl import Qwen3VLForConditionalGeneration

    from refineany3d.vlm.builder import build_processor, tiny_config, train_tokenizer
    from refineany3d.vlm.corpus import tokenizer_corpus
    from refineany3d.vlm.tokens import add_action_tokens, get_scheme

    tok = train_tokenizer(tokenizer_corpus(), sizes.vocab_size)
    proc = build_processor(tok)
    config = tiny_config(tok, sizes)
    if real_vocab:
        config.text_config.vocab_size = REAL_VOCAB_ROWS
    for key in ("deepstack_visual_indexes", "num_position_embeddings"):
        if hasattr(sizes, key):
            setattr(config.vision_config, key, getattr(sizes, key))
    config.text_config._attn_implementation = config._attn_implementation = attention(device)
    default = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        with torch.device(device):
            model = Qwen3VLForConditionalGeneration(config)
    finally:
        torch.set_default_dtype(default)
    add_action_tokens(model, proc.tokenizer, get_scheme("factored"))
    return model, proc


def attention(device: str) -> str:
    if device.startswith("cuda"):
        try:
            import flash_attn  # noqa: F401

            return "flash_attention_2"
        except ImportError:
            return "sdpa"
    return "sdpa"


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def make_batches(proc, n: int, root: Path):
    """n encoded training samples of the fixture (rendered, 320 px, CoT answers) + the pictures."""
    from refineany3d.vlm.data import Encoder, VLMDataset, collate, load_examples, render_example
    from refineany3d.vlm.fixtures import write_fixture
    from refineany3d.vlm.tokens import get_scheme

    scheme = get_scheme("factored")
    paths = write_fixture(root, n_objects=n // 9 + 2)
    examples, _ = load_examples(paths["samples"], paths["cot"], scheme, True)
    enc = Encoder(proc, scheme, 102400)
    ds = VLMDataset(examples[:n], paths["crops"], enc)
    batch = collate([ds[i] for i in range(n)], proc.tokenizer.pad_token_id)
    return batch, [render_example(e.row, paths["crops"]) for e in examples[:n]], enc


def bench_stage2(model, batch: dict, steps: int, device: str) -> dict:
    from torch.utils.flop_counter import FlopCounterMode

    from refineany3d.vlm.train import setup_stage2

    setup_stage2(model, unfreeze_vision=False)
    model.train()
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-5, weight_decay=0.0)
    batch = {k: v.to(device) for k, v in batch.items()}
    amp = torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=device.startswith("cuda"))

    def step():
        with amp:
            loss = model(**batch).loss
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)

    for _ in range(2):
        step()
    with FlopCounterMode(display=False) as counter:
        step()
    flops = counter.get_total_flops()
    times = []
    for _ in range(steps):
        sync(device)
        t0 = time.perf_counter()
        step()
        sync(device)
        times.append(time.perf_counter() - t0)
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    return {
        "step_s_min": min(times),
        "step_s_median": statistics.median(times),
        "flops_per_step": flops,
        "samples_per_s": batch["input_ids"].shape[0] / statistics.median(times),
        "trainable_params": trainable,
    }


def bench_decode(model, enc, images: list, batch: int, cot_tokens: int, device: str) -> dict:
    from refineany3d.vlm.decode import decode_images
    from refineany3d.vlm.tokens import get_scheme, resolve_vocab

    model.eval()
    vocab = resolve_vocab(enc.processor.tokenizer, get_scheme("factored"))
    out = {}
    for use_cot in (True, False):
        with torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=device.startswith("cuda")):
            decode_images(model, enc, vocab, images[:batch], use_cot, cot_tokens, batch)  # warm-up
            sync(device)
            t0 = time.perf_counter()
            res = decode_images(model, enc, vocab, images[:batch], use_cot, cot_tokens, batch)
            sync(device)
        dt = time.perf_counter() - t0
        out["with_cot" if use_cot else "without_cot"] = {
            "ms_per_object": 1000 * dt / len(res),
            "batch": len(res),
            "valid_rate": sum(r.valid for r in res) / len(res),
            "mean_generated_tokens": sum(r.n_tokens for r in res) / len(res),
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--decode-batch", type=int, default=16)
    ap.add_argument("--cot-tokens", type=int, default=96, help="CoT budget (a random model uses all of it)")
    ap.add_argument("--shape", choices=sorted(SHAPES), default="8b", help="the model's shape (random init)")
    ap.add_argument(
        "--precision",
        choices=["auto", "bf16", "amp"],
        default="auto",
        help="bf16 = pure bf16 weights + AdamW states; amp = fp32 master weights, bf16 autocast; auto = bf16 for 8b",
    )
    ap.add_argument("--cpu-smoke", action="store_true", help="run the code path with the tiny config on the CPU")
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_gpu_vlm.json"))
    args = ap.parse_args()
    if not torch.cuda.is_available() and not args.cpu_smoke:
        result = {"benchmark": "gpu_vlm", "skipped": "no CUDA device (torch.cuda.is_available() is False)"}
        atomic_write_json(args.out, result, indent=1)
        print(json.dumps(result))
        return 0
    t_start = time.perf_counter()
    device = "cpu" if args.cpu_smoke else "cuda"
    from refineany3d.config import TinyVLMConfig

    sizes = TinyVLMConfig() if args.cpu_smoke else SHAPES[args.shape]
    precision = (
        args.precision if args.precision != "auto" else ("bf16" if args.shape == "8b" and not args.cpu_smoke else "amp")
    )
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    model, proc = build_model(sizes, device, real_vocab=not args.cpu_smoke, dtype=dtype)
    n_params = sum(p.numel() for p in model.parameters())
    with tempfile.TemporaryDirectory() as tmp:
        batch, images, enc = make_batches(proc, max(args.batch, args.decode_batch), Path(tmp))
    train_batch = {k: (v[: args.batch] if k not in ("pixel_values", "image_grid_thw") else v) for k, v in batch.items()}
    train_batch["pixel_values"] = batch["pixel_values"][: args.batch * 400]
    train_batch["image_grid_thw"] = batch["image_grid_thw"][: args.batch]
    name = torch.cuda.get_device_name(0) if device == "cuda" else "cpu"
    s2 = bench_stage2(model, train_batch, args.steps, device)
    peak = peak_flops(name)
    s2["mfu"] = s2["flops_per_step"] / (s2["step_s_median"] * peak) if peak else None
    s2["peak_memory_gb"] = torch.cuda.max_memory_allocated() / 2**30 if device == "cuda" else None
    dec = bench_decode(model, enc, images, args.decode_batch, args.cot_tokens, device)
    result = {
        "benchmark": "gpu_vlm",
        "device": name,
        "cpu_smoke": args.cpu_smoke,
        "params": n_params,
        "model": f"{args.shape} shape, random-init Qwen3-VL (not a trained model)"
        if not args.cpu_smoke
        else "tiny (smoke)",
        "attention": attention(device),
        "dtype": "pure bf16 (weights, grads, AdamW states)"
        if precision == "bf16"
        else ("bf16 autocast, fp32 master" if device == "cuda" else "fp32"),
        "paper_ms_per_call": PAPER_MS_PER_CALL,
        "with_cot_ms_vs_paper": dec["with_cot"]["ms_per_object"] / PAPER_MS_PER_CALL,
        "seq_len": int(train_batch["input_ids"].shape[1]),
        "batch": args.batch,
        "peak_bf16_flops": peak,
        "stage2": s2,
        "decode": dec,
        "cot_budget_tokens": args.cot_tokens,
        "wall_s": time.perf_counter() - t_start,
        "torch": torch.__version__,
    }
    atomic_write_json(args.out, result, indent=1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

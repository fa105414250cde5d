"""VLM speed on the CPU, tiny model: Stage-1 / Stage-2 training samples/s and constrained-decode
ms/object with and without the CoT. Prints one JSON line, writes metrics/bench_vlm.json.

The model is the tiny random-init Qwen3-VL (~1 M parameters) built locally: these numbers say how
fast the real code path (processor, M-RoPE, deepstack, KV-cache generation, the grammar) runs
here, not how the paper's 8B model runs. Timings are min-of-N (best estimate without contention,
the machine's cores are shared) next to the median; the load average at start is recorded.

    .venv/bin/python benchmarks/vlm.py [--threads 1 2] [--steps 6] [--cot-tokens 32]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
import torch  # noqa: E402

from refineany3d.config import TinyVLMConfig  # noqa: E402
from refineany3d.io.atomic import atomic_write_json  # noqa: E402
from refineany3d.vlm import TINY_MODEL_LABEL  # noqa: E402
from refineany3d.vlm.builder import build_tiny, load_vlm  # noqa: E402
from refineany3d.vlm.data import Encoder, VLMDataset, collate, load_examples, render_example  # noqa: E402
from refineany3d.vlm.decode import decode_images  # noqa: E402
from refineany3d.vlm.fixtures import write_fixture  # noqa: E402
from refineany3d.vlm.tokens import add_action_tokens, get_scheme, resolve_vocab  # noqa: E402
from refineany3d.vlm.train import setup_stage1, setup_stage2  # noqa: E402


def timed(fn, repeats: int) -> tuple[float, float]:
    """(min, median) seconds of fn() over repeats runs, after one warm-up run."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def fresh_model(base: Path, scheme):
    model, proc = load_vlm(base)
    add_action_tokens(model, proc.tokenizer, scheme)
    return model, proc


def bench_train(base: Path, batch: dict, stage: int, steps: int) -> dict:
    """fwd + bwd + AdamW step on one prepared batch; samples/s from the min and the median."""
    scheme = get_scheme("factored")
    model, proc = fresh_model(base, scheme)
    if stage == 1:
        setup_stage1(model, resolve_vocab(proc.tokenizer, scheme))
    else:
        setup_stage2(model, unfreeze_vision=False)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-5, weight_decay=0.0)
    model.train()

    def step():
        loss = model(**batch).loss
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    best, med = timed(step, steps)
    n = batch["input_ids"].shape[0]
    return {
        "step_ms_min": 1000 * best,
        "step_ms_median": 1000 * med,
        "samples_per_s": n / best,
        "samples_per_s_median": n / med,
    }


def bench_decode(base: Path, images: list, cot_tokens: int, repeats: int) -> dict:
    scheme = get_scheme("factored")
    model, proc = fresh_model(base, scheme)
    model.eval()
    enc, vocab = Encoder(proc, scheme, 102400), resolve_vocab(proc.tokenizer, scheme)
    out = {}
    for use_cot in (True, False):
        for bs in (1, len(images)):
            res = []

            def run(res=res, use_cot=use_cot, bs=bs):
                res[:] = decode_images(
                    model, enc, vocab, images, use_cot=use_cot, max_cot_tokens=cot_tokens, batch_size=bs
                )

            best, med = timed(run, repeats)
            key = f"{'cot' if use_cot else 'nocot'}_b{bs}"
            out[key] = {
                "ms_per_object_min": 1000 * best / len(images),
                "ms_per_object_median": 1000 * med / len(images),
                "mean_generated_tokens": sum(r.n_tokens for r in res) / len(res),
                "valid_rate": sum(r.valid for r in res) / len(res),
            }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--cot-tokens", type=int, default=32, help="free-text budget of the CoT decode (forced length)")
    ap.add_argument("--out", type=Path, default=Path("metrics/bench_vlm.json"))
    args = ap.parse_args()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        paths = write_fixture(Path(tmp) / "data", n_objects=max(1, args.batch // 9 + 1))
        base = build_tiny(Path(tmp) / "tiny", TinyVLMConfig(), seed=0)
        scheme = get_scheme("factored")
        _, proc = fresh_model(base, scheme)
        examples, _ = load_examples(paths["samples"], paths["cot"], scheme, True)
        enc = Encoder(proc, scheme, 102400)
        ds = VLMDataset(examples[: args.batch], paths["crops"], enc)
        prep_best, _ = timed(lambda: collate([ds[i] for i in range(args.batch)], proc.tokenizer.pad_token_id), 3)
        batch = collate([ds[i] for i in range(args.batch)], proc.tokenizer.pad_token_id)
        images = [render_example(e.row, paths["crops"]) for e in examples[: args.batch]]
        per_threads = {}
        for t in args.threads:
            torch.set_num_threads(t)
            per_threads[str(t)] = {
                "stage1": bench_train(base, batch, 1, args.steps),
                "stage2": bench_train(base, batch, 2, args.steps),
                "decode": bench_decode(base, images, args.cot_tokens, max(2, args.steps // 2)),
            }
    result = {
        "benchmark": "vlm",
        "label": TINY_MODEL_LABEL,
        "device": "cpu",
        "batch": args.batch,
        "seq_len": int(batch["input_ids"].shape[1]),
        "image_side": enc.side,
        "prep_ms_per_sample_min": 1000 * prep_best / args.batch,
        "cot_budget_tokens": args.cot_tokens,
        "threads": per_threads,
        "loadavg_1min_at_start": load,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "torch": torch.__version__,
    }
    atomic_write_json(args.out, result, indent=1)
    print(json.dumps(result))


if __name__ == "__main__":
    sys.exit(main())

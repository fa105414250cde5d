"""Load a Qwen3-VL checkpoint folder, or build a tiny random one that the same loader reads.

    build_tiny(out_dir, sizes)   -> an ordinary HF folder: config.json, model.safetensors,
                                    tokenizer.json (+ config), processor_config.json, chat_template
    load_vlm(path)               -> (model, processor), offline (local_files_only), from either

The tiny model is Qwen3VLForConditionalGeneration with a small config (~1.3 M parameters:
hidden 128, 2 LLM layers, 2 vision blocks, patch 16, merge 2, deepstack [0, 1]) and a byte-level
BPE tokenizer trained here with the exact Qwen2 pre-tokenizer (NFC, the Qwen2 split regex,
ByteLevel) on a corpus generated locally (vlm.corpus). Its vocabulary is padded to a multiple
of `pad_vocab_to` rows with `reserved_rows` spare rows, like the real checkpoint's, so adding
the action tokens exercises the "ids inside the padded rows" path. The image processor uses the
Qwen3-VL values (patch 16, temporal 2, merge 2, mean/std 0.5); transformers' class defaults are
Qwen2-VL's.

Nothing here touches the hub: every from_pretrained call is local_files_only.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import torch

SPECIAL_TOKENS = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
)
CHAT_TEMPLATE = (
    "{%- for message in messages -%}"
    "<|im_start|>{{ message['role'] }}\n"
    "{%- if message['content'] is string -%}{{ message['content'] }}"
    "{%- else -%}{%- for item in message['content'] -%}"
    "{%- if item['type'] == 'image' or 'image' in item -%}<|vision_start|><|image_pad|><|vision_end|>"
    "{%- elif item['type'] == 'video' -%}<|vision_start|><|video_pad|><|vision_end|>"
    "{%- elif item['type'] == 'text' -%}{{ item['text'] }}{%- endif -%}"
    "{%- endfor -%}{%- endif -%}"
    "<|im_end|>\n"
    "{%- endfor -%}"
    "{%- if add_generation_prompt -%}<|im_start|>assistant\n{%- endif -%}"
)
QWEN3VL_IMAGE = {
    "patch_size": 16,
    "temporal_patch_size": 2,
    "merge_size": 2,
    "image_mean": [0.5, 0.5, 0.5],
    "image_std": [0.5, 0.5, 0.5],
}
TINY_MARKER = "refineany3d_tiny.json"


def train_tokenizer(corpus: Iterable[str], vocab_size: int = 2000):
    """A byte-level BPE with the Qwen2 pipeline, wrapped as an HF fast tokenizer (eos = <|im_end|>)."""
    from tokenizers import Regex, Tokenizer, decoders, models, normalizers, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast
    from transformers.models.qwen2.tokenization_qwen2 import PRETOKENIZE_REGEX

    tok = Tokenizer(models.BPE(unk_token=None, byte_fallback=False, fuse_unk=False))
    tok.normalizer = normalizers.NFC()
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.Split(Regex(PRETOKENIZE_REGEX), behavior="isolated", invert=False),
            pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
        ]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=list(SPECIAL_TOKENS),
        show_progress=False,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
    )
    tok.train_from_iterator(list(corpus), trainer=trainer)
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        extra_special_tokens=list(SPECIAL_TOKENS[1:]),
        chat_template=CHAT_TEMPLATE,
        model_max_length=32768,
    )


def build_processor(tokenizer):
    """Qwen3VLProcessor with the Qwen3-VL image-processor values and the tokenizer's chat template."""
    from transformers import Qwen2VLImageProcessor
    from transformers.models.qwen3_vl import Qwen3VLProcessor, Qwen3VLVideoProcessor

    size = {"shortest_edge": 64 * 32 * 32, "longest_edge": 16384 * 32 * 32}
    ip = Qwen2VLImageProcessor(size=size, **QWEN3VL_IMAGE)
    vp = Qwen3VLVideoProcessor(size=size, **QWEN3VL_IMAGE)
    return Qwen3VLProcessor(
        image_processor=ip, tokenizer=tokenizer, video_processor=vp, chat_template=tokenizer.chat_template
    )


def round_up(n: int, multiple: int) -> int:
    return n if multiple <= 1 else -(-n // multiple) * multiple


def tiny_config(tokenizer, sizes):
    """Qwen3VLConfig for the tiny model; `sizes` has the TinyVLMConfig fields (refineany3d.config)."""
    from transformers.models.qwen3_vl import Qwen3VLConfig

    head_dim = sizes.hidden_size // sizes.num_heads
    half = head_dim // 2  # mrope_section must sum to head_dim / 2 (the default assumes head_dim 128)
    t = half - 2 * (half * 5 // 16)
    section = [t, half * 5 // 16, half * 5 // 16]
    text = {
        "vocab_size": round_up(len(tokenizer) + sizes.reserved_rows, sizes.pad_vocab_to),
        "hidden_size": sizes.hidden_size,
        "intermediate_size": sizes.intermediate_size,
        "num_hidden_layers": sizes.num_layers,
        "num_attention_heads": sizes.num_heads,
        "num_key_value_heads": sizes.num_kv_heads,
        "head_dim": head_dim,
        "max_position_embeddings": 4096,
        "rope_parameters": {
            "rope_type": "default",
            "rope_theta": 5e6,
            "mrope_section": section,
            "mrope_interleaved": True,
        },
        "pad_token_id": tokenizer.pad_token_id,
    }
    vision = {
        "depth": sizes.vision_depth,
        "hidden_size": sizes.vision_hidden_size,
        "intermediate_size": sizes.vision_intermediate_size,
        "num_heads": sizes.vision_num_heads,
        "patch_size": 16,
        "spatial_merge_size": 2,
        "temporal_patch_size": 2,
        "out_hidden_size": sizes.hidden_size,
        "num_position_embeddings": 576,
        "deepstack_visual_indexes": list(range(min(sizes.vision_depth, sizes.num_layers, 2))),
    }
    ids = {
        name: tokenizer.convert_tokens_to_ids(tok)
        for name, tok in (
            ("image_token_id", "<|image_pad|>"),
            ("video_token_id", "<|video_pad|>"),
            ("vision_start_token_id", "<|vision_start|>"),
            ("vision_end_token_id", "<|vision_end|>"),
        )
    }
    return Qwen3VLConfig(text_config=text, vision_config=vision, tie_word_embeddings=bool(sizes.tie_embeddings), **ids)


def build_tiny(out_dir: str | Path, sizes, extra_corpus: Iterable[str] = (), seed: int = 0) -> Path:
    """Write a tiny random Qwen3-VL HF folder (random init from `seed`); returns out_dir."""
    from transformers.models.qwen3_vl import Qwen3VLForConditionalGeneration

    from .corpus import tokenizer_corpus

    out = Path(out_dir)
    tok = train_tokenizer(tokenizer_corpus(extra_corpus, seed=seed), sizes.vocab_size)
    processor = build_processor(tok)
    torch.manual_seed(seed)
    model = Qwen3VLForConditionalGeneration(tiny_config(tok, sizes))
    set_generation_ids(model, tok)
    save_vlm(model, processor, out)
    n = sum(p.numel() for p in model.parameters())
    (out / TINY_MARKER).write_text(
        json.dumps(
            {
                "tiny": True,
                "params": n,
                "seed": seed,
                "sizes": vars(sizes) if hasattr(sizes, "__dict__") else dict(sizes),
            },
            indent=1,
        )
    )
    return out


def set_generation_ids(model, tokenizer) -> None:
    """generation_config: end-of-turn as EOS, pad id (the saved default has no eos; probe G12)."""
    im_end = tokenizer.convert_tokens_to_ids("<|im_end|>")
    model.generation_config.eos_token_id = [im_end]
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    model.generation_config.do_sample = False


def save_vlm(model, processor, out_dir: str | Path) -> Path:
    """save_pretrained of model (safetensors) + processor (tokenizer, chat template) into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out, safe_serialization=True)
    processor.save_pretrained(out)
    return out


def resolve_dtype(dtype: str, device: str) -> torch.dtype:
    """'auto' = bf16 on CUDA, fp32 on CPU."""
    if dtype == "auto":
        return torch.bfloat16 if str(device).startswith("cuda") else torch.float32
    return {
        "float32": torch.float32,
        "fp32": torch.float32,
        "bfloat16": torch.bfloat16,
        "bf16": torch.bfloat16,
        "float16": torch.float16,
        "fp16": torch.float16,
    }[dtype]


def resolve_attention(attn: str, device: str) -> str:
    """'auto' = flash_attention_2 on CUDA when flash_attn is importable, else sdpa."""
    if attn != "auto":
        return attn
    if str(device).startswith("cuda"):
        try:
            import flash_attn  # noqa: F401

            return "flash_attention_2"
        except ImportError:
            return "sdpa"
    return "sdpa"


def load_vlm(path: str | Path, dtype: str = "auto", device: str = "cpu", attn: str = "auto"):
    """(model, processor) from a local HF folder (a real Qwen3-VL checkpoint or a tiny one); offline."""
    from transformers import AutoModelForImageTextToText, AutoProcessor

    path = Path(path)
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"{path}: not a model folder (no config.json)")
    processor = AutoProcessor.from_pretrained(path, local_files_only=True)
    model = AutoModelForImageTextToText.from_pretrained(
        path,
        local_files_only=True,
        dtype=resolve_dtype(dtype, device),
        attn_implementation=resolve_attention(attn, device),
    )
    return model.to(device), processor


def is_tiny(path: str | Path) -> bool:
    return (Path(path) / TINY_MARKER).is_file()

"""A trained VLM folder, loaded and ready to decode: model + processor + scheme + token ids + sizing.

Reads what the folder says about itself: `action_tokens.json` (an exported refiner, vlm.export)
or `run.json` (a stage-1/2 training folder) give the token scheme, the pixel budget and whether
it is the tiny CPU model. Used by the `vlm` decide backend, the evaluation, the benchmark and the
small OpenAI-compatible server.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from . import TINY_MODEL_LABEL
from .builder import is_tiny, load_vlm
from .data import Encoder
from .decode import Decoded, decode_images
from .runinfo import read_run_info
from .tokens import ActionVocab, TokenScheme, get_scheme, resolve_vocab

CONTRACT_FILE = "action_tokens.json"
DEFAULT_MAX_PIXELS = 102400


def folder_description(folder: str | Path) -> dict:
    """{scheme, max_pixels, label, use_cot, max_cot_tokens} from action_tokens.json, else run.json."""
    folder = Path(folder)
    contract = folder / CONTRACT_FILE
    if contract.is_file():
        c = json.loads(contract.read_text())
        return {
            "scheme": c["scheme"],
            "max_pixels": c["max_pixels"],
            "label": c.get("label", ""),
            "use_cot": c.get("infer_use_cot", c.get("trained_with_cot", True)),
            "max_cot_tokens": c.get("max_cot_tokens", 160),
        }
    run = read_run_info(folder)
    params = run.get("params", {})
    if not run:
        raise FileNotFoundError(f"{folder}: neither {CONTRACT_FILE} nor run.json: not a RefineAny3D VLM folder")
    return {
        "scheme": run.get("scheme", params.get("token_scheme", "factored")),
        "max_pixels": params.get("max_pixels", DEFAULT_MAX_PIXELS),
        "label": run.get("label", ""),
        "use_cot": params.get("use_cot", True),
        "max_cot_tokens": params.get("max_cot_tokens", 160),
    }


def pick_device(device: str = "auto") -> str:
    return ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device


@dataclass
class VLMRuntime:
    """Everything decoding needs, resolved once."""

    folder: Path
    model: object
    processor: object
    scheme: TokenScheme
    vocab: ActionVocab
    encoder: Encoder
    description: dict

    @classmethod
    def load(cls, folder: str | Path, device: str = "auto", dtype: str = "auto", attn: str = "auto") -> VLMRuntime:
        folder = Path(folder)
        desc = folder_description(folder)
        if is_tiny(folder) or (folder / "base_tiny").is_dir():
            desc["label"] = desc.get("label") or TINY_MODEL_LABEL
        model, processor = load_vlm(folder, dtype=dtype, device=pick_device(device), attn=attn)
        model.eval()
        scheme = get_scheme(desc["scheme"])
        vocab = resolve_vocab(processor.tokenizer, scheme)
        return cls(folder, model, processor, scheme, vocab, Encoder(processor, scheme, desc["max_pixels"]), desc)

    @property
    def label(self) -> str:
        return self.description.get("label", "")

    def decode(
        self,
        images: Sequence[np.ndarray],
        use_cot: bool = True,
        max_cot_tokens: int | None = None,
        batch_size: int = 16,
    ) -> list[Decoded]:
        budget = self.description["max_cot_tokens"] if max_cot_tokens is None else max_cot_tokens
        return decode_images(self.model, self.encoder, self.vocab, images, use_cot, budget, batch_size)

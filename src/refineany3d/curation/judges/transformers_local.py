"""Judge backend for a local VLM checkpoint folder (Qwen3-VL through transformers).

    dvc exp run -S semantic_filter.backend=transformers -S semantic_filter.checkpoint=models/Qwen3-VL-8B-Instruct

transformers, torch and torchvision are imported lazily (only when this judge is built), so the
package imports without them. The folder must hold what `save_pretrained` writes (config,
weights, processor / tokenizer files, chat template); it is loaded with AutoProcessor and
AutoModelForImageTextToText (which resolves to Qwen3VLForConditionalGeneration for Qwen3-VL)
with HF_HUB_OFFLINE semantics: nothing is downloaded. Crops are batched with left padding and
decoded greedily; an answer that does not validate is asked again with sampling (seeded, so a
rerun gives the same answers) up to `malformed_retries` times, then recorded as malformed.
Unlike the server backend there is no constrained decoding here: the JSON is only validated.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from .base import SYSTEM_PROMPT, JudgeOutcome, JudgeRequest, MalformedAnswer, parse_judgment, prompt_hash, render_prompt

log = logging.getLogger(__name__)


class BackendUnavailable(ImportError):
    """transformers / torch / torchvision are not installed in this environment."""


def require_transformers():
    """Import transformers + torch, or raise BackendUnavailable naming what to install."""
    try:
        import torch  # noqa: F401
        import torchvision  # noqa: F401  (Qwen3VLProcessor needs it, see docs/vlm notes G1)
        import transformers
    except ImportError as exc:
        raise BackendUnavailable(
            f"the transformers judge backend needs transformers, torch and torchvision ({exc}); install the "
            "project's pinned VLM extras, or use semantic_filter.backend=openai / heuristic"
        ) from None
    return transformers


class TransformersJudge:
    """Greedy generation with a local Qwen3-VL (or any AutoModelForImageTextToText) checkpoint."""

    backend = "transformers-local"

    def __init__(
        self,
        checkpoint: str | Path,
        *,
        device: str = "auto",
        dtype: str = "auto",
        batch_size: int = 4,
        max_new_tokens: int = 300,
        malformed_retries: int = 1,
        temperature: float = 0.7,
        seed: int = 0,
    ) -> None:
        self.checkpoint = Path(checkpoint)
        if not (self.checkpoint / "config.json").is_file():
            raise FileNotFoundError(f"{self.checkpoint}: not a model checkpoint folder (no config.json)")
        transformers = require_transformers()
        import torch

        self.model = str(checkpoint)  # as configured: the id written to outputs and cache keys
        self.batch_size, self.max_new_tokens = max(1, int(batch_size)), int(max_new_tokens)
        self.malformed_retries, self.temperature, self.seed = int(malformed_retries), float(temperature), int(seed)
        self.device = ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
        self._torch = torch
        self.processor = transformers.AutoProcessor.from_pretrained(self.checkpoint, local_files_only=True)
        self.processor.tokenizer.padding_side = "left"
        self.net = self._load_model(transformers, torch, dtype)
        self.versions = {"transformers": transformers.__version__, "torch": torch.__version__}

    def _load_model(self, transformers, torch, dtype: str):
        torch_dtype = "auto" if dtype == "auto" else getattr(torch, dtype)
        major = int(transformers.__version__.split(".")[0])
        kw = {"dtype": torch_dtype} if major >= 5 else {"torch_dtype": torch_dtype}
        net = transformers.AutoModelForImageTextToText.from_pretrained(self.checkpoint, local_files_only=True, **kw)
        return net.to(self.device).eval()

    def describe(self) -> dict:
        return {
            "backend": self.backend,
            "model": self.model,
            "checkpoint": str(self.checkpoint),
            "stand_in": False,
            "device": self.device,
            "batch_size": self.batch_size,
            "max_new_tokens": self.max_new_tokens,
            "malformed_retries": self.malformed_retries,
            "retry_temperature": self.temperature,
            "prompt_hash": prompt_hash(),
            **self.versions,
        }

    def close(self) -> None:
        pass

    def judge(self, requests: Sequence[JudgeRequest]) -> list[JudgeOutcome]:
        outcomes: list[JudgeOutcome] = []
        for i in range(0, len(requests), self.batch_size):
            outcomes.extend(self.judge_batch(requests[i : i + self.batch_size]))
        return outcomes

    def judge_batch(self, batch: Sequence[JudgeRequest]) -> list[JudgeOutcome]:
        """Greedy first; rows whose answers do not validate are asked again with sampling."""
        results: dict[int, JudgeOutcome] = {}
        pending = list(range(len(batch)))
        for attempt in range(1 + self.malformed_retries):
            texts = self.generate([batch[i] for i in pending], attempt)
            still = []
            for i, text in zip(pending, texts):
                try:
                    results[i] = JudgeOutcome(
                        batch[i].ann_id, "ok", parse_judgment(text), raw=text, attempts=attempt + 1
                    )
                except MalformedAnswer as exc:
                    results[i] = JudgeOutcome(
                        batch[i].ann_id,
                        "malformed",
                        raw=text,
                        attempts=attempt + 1,
                        error=f"judge answer malformed after {attempt + 1} answer(s): {exc}",
                    )
                    still.append(i)
            pending = still
            if not pending:
                break
        return [results[i] for i in range(len(batch))]

    def generate(self, batch: Sequence[JudgeRequest], attempt: int) -> list[str]:
        """Decoded answers (new tokens only) for a batch of crops."""
        from PIL import Image

        torch = self._torch
        texts = [
            self.processor.apply_chat_template(conversation(r), tokenize=False, add_generation_prompt=True)
            for r in batch
        ]
        images = [Image.fromarray(r.image) for r in batch]
        enc = self.processor(text=texts, images=images, padding=True, return_tensors="pt").to(self.device)
        tok = self.processor.tokenizer
        eos = self.net.generation_config.eos_token_id or tok.convert_tokens_to_ids("<|im_end|>")
        sample = attempt > 0
        if sample:
            torch.manual_seed(self.seed + attempt)
        with torch.inference_mode():
            out = self.net.generate(
                **enc,
                max_new_tokens=self.max_new_tokens,
                do_sample=sample,
                temperature=self.temperature if sample else None,
                top_p=None,
                top_k=None,
                eos_token_id=eos,
                pad_token_id=tok.pad_token_id,
            )
        tail = out[:, enc["input_ids"].shape[1] :]  # (B, new tokens)
        return tok.batch_decode(tail, skip_special_tokens=True)


def conversation(req: JudgeRequest) -> list[dict]:
    """The chat messages for one crop (the image placeholder comes before the text)."""
    return [
        {"role": "system", "content": [{"type": "text", "text": SYSTEM_PROMPT}]},
        {
            "role": "user",
            "content": [
                {"type": "image"},
                {"type": "text", "text": render_prompt(req.claimed_category, req.image.shape[0])},
            ],
        },
    ]

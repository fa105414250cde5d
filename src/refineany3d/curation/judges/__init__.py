"""Semantic judge backends behind one interface (`Judge.judge(requests) -> outcomes`).

* `OpenAICompatJudge` (backend "openai-compat"): an OpenAI-compatible server, e.g. vLLM or SGLang
  serving Qwen3-VL-30B-A3B-Instruct (the paper's judge);
* `TransformersJudge` (backend "transformers-local"): a local checkpoint folder, lazy imports;
* `HeuristicJudge` (backend "heuristic-standin"): the offline deterministic STAND-IN for CI and
  the embedded demo; it cannot recognise categories (see its module docstring).

`make_judge(cfg)` builds the configured one; VLM backends are wrapped in `CachedJudge`.
"""

from __future__ import annotations

import os
from pathlib import Path

from ...config import SemanticFilterConfig
from .base import (
    CLOSED_SET,
    GRADED_FIELDS,
    JUDGMENT_COLUMNS,
    LEVELS,
    Judge,
    JudgeOutcome,
    JudgeRequest,
    JudgeUnavailable,
    Judgment,
    MalformedAnswer,
    keep_decision,
    parse_judgment,
    prompt_hash,
    prompt_spec,
    render_prompt,
)
from .cache import CachedJudge, ResponseCache
from .heuristic import HeuristicJudge
from .openai_compat import OpenAICompatJudge, ServerConfigError

FALLBACK_KEY_ENV = "OPENAI_API_KEY"


def api_key_from_env(name: str) -> str | None:
    """The API key from $name, else $OPENAI_API_KEY, else None (a local vLLM needs none)."""
    return os.environ.get(name) or os.environ.get(FALLBACK_KEY_ENV) or None


def make_judge(cfg: SemanticFilterConfig, base: str | Path = ".") -> Judge:
    """The configured backend; VLM backends answer through the disk cache under cfg.cache_dir."""
    if cfg.backend == "heuristic":
        return HeuristicJudge()
    if cfg.backend == "openai":
        inner: Judge = OpenAICompatJudge(
            cfg.base_url,
            cfg.model,
            api_key_from_env(cfg.api_key_env),
            concurrency=cfg.concurrency,
            timeout_s=cfg.timeout_s,
            max_retries=cfg.max_retries,
            malformed_retries=cfg.malformed_retries,
            backoff_s=cfg.backoff_s,
            structured_output=cfg.structured_output,
            max_tokens=cfg.max_tokens,
            temperature=cfg.temperature,
        )
    else:
        from .transformers_local import TransformersJudge

        ckpt = Path(cfg.checkpoint)
        inner = TransformersJudge(
            ckpt if ckpt.is_absolute() else Path(base) / ckpt,
            device=cfg.device,
            dtype=cfg.dtype,
            batch_size=cfg.concurrency,
            max_new_tokens=cfg.max_tokens,
            malformed_retries=cfg.malformed_retries,
        )
        inner.model = cfg.checkpoint
    cache_dir = Path(cfg.cache_dir)
    return CachedJudge(inner, ResponseCache(cache_dir if cache_dir.is_absolute() else Path(base) / cache_dir))


__all__ = [
    "CLOSED_SET",
    "GRADED_FIELDS",
    "JUDGMENT_COLUMNS",
    "LEVELS",
    "CachedJudge",
    "HeuristicJudge",
    "Judge",
    "JudgeOutcome",
    "JudgeRequest",
    "JudgeUnavailable",
    "Judgment",
    "MalformedAnswer",
    "OpenAICompatJudge",
    "ResponseCache",
    "ServerConfigError",
    "api_key_from_env",
    "keep_decision",
    "make_judge",
    "parse_judgment",
    "prompt_hash",
    "prompt_spec",
    "render_prompt",
]

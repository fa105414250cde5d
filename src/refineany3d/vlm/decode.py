"""Greedy decoding with the action grammar enforced (paper App. "Decoding").

    free CoT text  ->  direction token  ->  magnitude token (none after <depth_ok>)  ->  <|im_end|>

`ActionGrammar` is a transformers LogitsProcessor that masks, per row and per step, every token
the grammar forbids: free text may use any ordinary token and may start the action with a
direction token whenever the model chooses, but never a magnitude token, the end-of-turn token,
a chat/vision special token or a padded (unused) embedding row; after `max_free` free tokens only
the three direction tokens remain; after a direction, only the three magnitude tokens (only the
end-of-turn after <depth_ok>); after a magnitude, only the end-of-turn. So every row ends with a
valid action within max_free + 3 tokens. The joint scheme has one action token instead of two;
the plain-text ablation is decoded freely and parsed back (a parse failure is reported, and the
decision falls back to <depth_ok>: no move).

Batches are left-padded, so every row's answer starts at the same position (M-RoPE handles the
padding; batched and single logits agree, probe notes §5). Skipping the CoT prefills
"Action: " and forces the direction at the first generated position.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from transformers import LogitsProcessor, LogitsProcessorList

from ..actions import ALL_ACTIONS, Action
from .data import Encoder, collate
from .prompt import NO_COT_PREFILL
from .tokens import ActionVocab

FREE, NEED_DIR, NEED_MAG, NEED_END = 0, 1, 2, 3
PLAIN_EXTRA_TOKENS = 24  # plain-text ablation: room for the verbalised action after the CoT budget


@dataclass(frozen=True)
class Decoded:
    """One decoded answer: the action, the generated text, whether the grammar/parse held."""

    action: Action
    text: str
    valid: bool
    n_tokens: int


class ActionGrammar(LogitsProcessor):
    """TEXT* DIR MAG? END per row (factored), TEXT* JOINT END (joint); see the module docstring."""

    def __init__(
        self, vocab: ActionVocab, prompt_len: int, n_rows: int, n_tokens: int, max_free: int, banned: Sequence[int] = ()
    ) -> None:
        self.vocab, self.prompt_len, self.max_free = vocab, int(prompt_len), int(max_free)
        first = list(vocab.dir_ids if vocab.scheme == "factored" else vocab.joint_ids)
        self.first = torch.tensor(first)
        self.second = torch.tensor(list(vocab.mag_ids))
        self.masks = self.build_masks(n_rows, n_tokens, first, banned)

    def build_masks(self, n_rows: int, n_tokens: int, first: list[int], banned: Sequence[int]) -> torch.Tensor:
        """(4, V) bool: allowed tokens in FREE, NEED_DIR, NEED_MAG, NEED_END."""
        m = torch.zeros(4, n_rows, dtype=torch.bool)
        m[FREE, :n_tokens] = True
        m[FREE, list(self.vocab.mag_ids) + [self.vocab.end_id] + list(banned)] = False
        m[FREE, first] = True
        m[NEED_DIR, first] = True
        if self.vocab.mag_ids:
            m[NEED_MAG, list(self.vocab.mag_ids)] = True
        m[NEED_END, self.vocab.end_id] = True
        return m

    def states(self, input_ids: torch.Tensor) -> torch.Tensor:
        """(B,) grammar state of each row from its generated tail."""
        tail = input_ids[:, self.prompt_len :]  # (B, n)
        first = torch.isin(tail, self.first.to(tail.device)).any(1)
        if self.vocab.scheme == "joint":
            second_done = first
        else:
            ok = (tail == self.vocab.ok_id).any(1)
            second_done = ok | torch.isin(tail, self.second.to(tail.device)).any(1)
        free = torch.full_like(first, tail.shape[1] >= self.max_free)
        state = torch.where(free, NEED_DIR, FREE)
        state = torch.where(first, NEED_MAG, state)
        return torch.where(second_done, NEED_END, state)

    def __call__(self, input_ids: torch.LongTensor, scores: torch.FloatTensor) -> torch.FloatTensor:
        allowed = self.masks.to(scores.device)[self.states(input_ids)]  # (B, V)
        return scores.masked_fill(~allowed[:, : scores.shape[1]], float("-inf"))


def banned_ids(tokenizer, vocab: ActionVocab) -> list[int]:
    """Special tokens free text must not produce (chat, vision, padding), action ids excluded."""
    keep = set(vocab.new_ids)
    ids = {tokenizer.convert_tokens_to_ids(t) for t in tokenizer.all_special_tokens}
    ids.discard(None)
    return sorted(int(i) for i in ids if i not in keep)


def decode_images(
    model,
    encoder: Encoder,
    vocab: ActionVocab,
    images: Sequence[np.ndarray],
    use_cot: bool = True,
    max_cot_tokens: int = 160,
    batch_size: int = 16,
) -> list[Decoded]:
    """Greedy constrained decoding of each rendered picture; same order; batched, left-padded."""
    out: list[Decoded] = []
    for i in range(0, len(images), batch_size):
        out.extend(decode_batch(model, encoder, vocab, images[i : i + batch_size], use_cot, max_cot_tokens))
    return out


@torch.no_grad()
def decode_batch(
    model,
    encoder: Encoder,
    vocab: ActionVocab,
    images: Sequence[np.ndarray],
    use_cot: bool,
    max_cot_tokens: int,
    prompts: Sequence[str] | None = None,
    prefill: str | None = None,
) -> list[Decoded]:
    """One generate() call. `prompts` (chat-templated, ending where the answer starts) and their
    common `prefill` override the scheme's prompt (the serving path)."""
    tok = encoder.processor.tokenizer
    if prefill is None:
        prefill = "" if use_cot else NO_COT_PREFILL
    texts = list(prompts) if prompts is not None else [None] * len(images)
    batch = collate(
        [encoder.encode_prompt(im, prefill, text) for im, text in zip(images, texts)],
        tok.pad_token_id,
        padding_side="left",
    )
    device = next(model.parameters()).device
    batch = {k: v.to(device) for k, v in batch.items()}
    batch["pixel_values"] = batch["pixel_values"].to(model.dtype)
    prompt_len = batch["input_ids"].shape[1]
    max_free = max_cot_tokens if use_cot else 0
    if vocab.scheme == "plain":
        procs, budget = LogitsProcessorList(), max_free + PLAIN_EXTRA_TOKENS
    else:
        grammar = ActionGrammar(
            vocab, prompt_len, model.get_output_embeddings().weight.shape[0], len(tok), max_free, banned_ids(tok, vocab)
        )
        procs, budget = LogitsProcessorList([grammar]), max_free + 3
    seqs = model.generate(
        **batch,
        logits_processor=procs,
        max_new_tokens=budget,
        do_sample=False,
        eos_token_id=vocab.end_id,
        pad_token_id=tok.pad_token_id,
    )
    return [parse_tail(row[prompt_len:].tolist(), tok, vocab, encoder.scheme, prefill) for row in seqs]


def parse_tail(tail: list[int], tokenizer, vocab: ActionVocab, scheme, prefill: str) -> Decoded:
    """Decoded answer of one row's generated ids (padding and end-of-turn stripped)."""
    if vocab.end_id in tail:
        tail = tail[: tail.index(vocab.end_id)]
    text = prefill + tokenizer.decode(tail, skip_special_tokens=False)
    if vocab.scheme == "plain":
        try:
            return Decoded(scheme.parse(text), text, True, len(tail))
        except ValueError:
            return Decoded(ALL_ACTIONS[6], text, False, len(tail))
    try:
        return Decoded(vocab.action_from_ids(tail), text, True, len(tail))
    except ValueError:  # only reachable if generation stopped early (it cannot under the grammar)
        return Decoded(ALL_ACTIONS[6], text, False, len(tail))


def timed_decode(
    model, encoder: Encoder, vocab: ActionVocab, images: Sequence[np.ndarray], **kw
) -> tuple[list[Decoded], float]:
    """decode_images and its wall time per object (ms)."""
    t0 = time.perf_counter()
    res = decode_images(model, encoder, vocab, images, **kw)
    return res, 1000.0 * (time.perf_counter() - t0) / max(1, len(images))

"""Is a generated chain of thought reasoning, or repetition? (issue 14)

A random-init model trained on template CoTs can lower its loss by looping a phrase ("the box is
a the box is a ..."), and a CoT can state one direction while the Action line takes another. Both
are measured on the decoded answers of the inference path (`evaluate.evaluate_runtime`):

    distinct_sentence_share  distinct sentences / all sentences over the split (one CoT for every
                             image, or one sentence looped, scores low)
    repetitive_share         answers in which a word 4-gram occurs 3 or more times
    validator_pass_rate      answers that pass the CoT stage's own rules (curation.cot.core) that
                             apply to a generated text: structure and word budgets, no units outside
                             Recall, the object named, and a decision sentence that states the decoded
                             action's direction and step size. The framing rule (a per-sample draw
                             the model is not told) and the Action-line rule (the grammar forces it)
                             are left out.
    agreement_rate           answers whose CoT states exactly one direction: the Action line's
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence

from ..actions import Action
from ..curation.cot.core import (
    CotTarget,
    check_decision,
    check_identify,
    check_recall,
    check_structure,
    check_units,
    find_quantity,
    stated_directions,
    step_view,
)

SENTENCE_SPLIT = re.compile(r"(?<=[.!?])\s+")
ACTION_START = re.compile(r"action\s*:|<", re.IGNORECASE)


def cot_body(text: str) -> str:
    """The free text before the Action line / the first action token."""
    m = ACTION_START.search(text)
    return (text[: m.start()] if m else text).strip()


def sentences(body: str) -> list[str]:
    return [s.strip() for s in SENTENCE_SPLIT.split(body) if s.strip()]


def is_repetitive(body: str, n: int = 4, times: int = 3) -> bool:
    """True when some word n-gram occurs `times` or more times (a looping answer)."""
    words = body.lower().split()
    grams = Counter(tuple(words[i : i + n]) for i in range(len(words) - n + 1))
    return bool(grams) and max(grams.values()) >= times


def as_steps(parts: Sequence[str]) -> dict[str, str] | None:
    """identify (first), decision (last), recall (the middle sentences that state a size with units)
    and evidence (the other middle ones); None below 3 sentences."""
    if len(parts) < 3:
        return None
    middle = parts[1:-1]
    recall = [p for p in middle if find_quantity(step_view(p))]
    evidence = [p for p in middle if p not in recall]
    return {"identify": parts[0], "recall": " ".join(recall), "evidence": " ".join(evidence), "decision": parts[-1]}


def validator_problems(body: str, action: Action, category: str) -> list[str]:
    """The applicable rules of the CoT stage's validator that a generated CoT breaks."""
    steps = as_steps(sentences(body))
    if steps is None:
        return [f"{len(sentences(body))} sentences (identify, evidence and decision need at least 3)"]
    views = {name: step_view(text) for name, text in steps.items()}
    target = CotTarget("", 0, category, action, "mixed", not steps["recall"], "", "", "")
    out = check_structure(views, target) + check_units(views)
    if steps["recall"]:
        out += check_recall(views["recall"])
    if category:
        out += check_identify(views["identify"], category)
    return out + check_decision(views["decision"], action)


def agrees(body: str, action: Action) -> bool:
    """The CoT states exactly one direction, the decoded action's."""
    return stated_directions(step_view(body)) == {action.direction}


def cot_quality(texts: Sequence[str], actions: Sequence[Action], categories: Sequence[str]) -> dict:
    """The four rates above over decoded answers (text, decoded action, the object's category)."""
    bodies = [cot_body(t) for t in texts]
    all_sentences = [s.lower() for b in bodies for s in sentences(b)]
    n = max(1, len(bodies))
    return {
        "n": len(bodies),
        "distinct_sentence_share": len(set(all_sentences)) / max(1, len(all_sentences)),
        "repetitive_share": sum(map(is_repetitive, bodies)) / n,
        "validator_pass_rate": sum(not validator_problems(b, a, c) for b, a, c in zip(bodies, actions, categories)) / n,
        "agreement_rate": sum(agrees(b, a) for b, a in zip(bodies, actions)) / n,
    }

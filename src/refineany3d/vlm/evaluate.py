"""DirAcc / FullAcc of a trained VLM on held-out samples, with and without the CoT, and its cost.

DirAcc = the predicted direction equals the target's; FullAcc = direction and magnitude both
right, where an ok target counts as right when the direction is ok (DESIGN §3). Decoding is the
inference path itself (constrained greedy, batched), so `ms_per_object` is what the refinement
loop pays per call. Skipping the CoT prefills "Action: " and decodes only the action tokens:
the two rows of the result say what the CoT costs in time and buys in accuracy.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..actions import Action, Direction
from .cot_quality import cot_quality
from .data import VLMExample, render_example
from .runtime import VLMRuntime


def action_correct(pred: Action, target: Action) -> tuple[bool, bool]:
    """(direction right, fully right); an ok target is fully right when the direction is ok."""
    dir_ok = pred.direction == target.direction
    if target.direction is Direction.OK:
        return dir_ok, dir_ok
    return dir_ok, dir_ok and pred.magnitude == target.magnitude


def score(preds: Sequence[Action], targets: Sequence[Action]) -> dict:
    pairs = [action_correct(p, t) for p, t in zip(preds, targets)]
    n = max(1, len(pairs))
    return {"n": len(pairs), "dir_acc": sum(d for d, _ in pairs) / n, "full_acc": sum(f for _, f in pairs) / n}


def evaluate_runtime(
    rt: VLMRuntime,
    examples: Sequence[VLMExample],
    crops_dir: str | Path,
    modes=(True, False),
    max_cot_tokens: int | None = None,
    batch_size: int = 16,
    images: Sequence[np.ndarray] | None = None,
) -> dict:
    """{"with_cot": {...}, "without_cot": {...}} with accuracies, valid-answer rate and ms/object;
    `images` = the examples' rendered samples when the caller has them already (else rendered here)."""
    if images is None:
        images = [render_example(ex.row, crops_dir) for ex in examples]
    elif len(images) != len(examples):
        raise ValueError(f"evaluate_runtime: {len(images)} images for {len(examples)} examples")
    targets = [ex.action for ex in examples]
    out = {"model": str(rt.folder), "label": rt.label, "scheme": rt.scheme.name, "n": len(examples)}
    for use_cot in modes:
        t0 = time.perf_counter()
        res = rt.decode(images, use_cot=use_cot, max_cot_tokens=max_cot_tokens, batch_size=batch_size)
        ms = 1000.0 * (time.perf_counter() - t0) / max(1, len(images))
        row = score([r.action for r in res], targets)
        row.update(
            {
                "ms_per_object": ms,
                "valid_rate": sum(r.valid for r in res) / max(1, len(res)),
                "mean_generated_tokens": sum(r.n_tokens for r in res) / max(1, len(res)),
                "example_answer": res[0].text if res else "",
            }
        )
        if use_cot:  # is the generated CoT reasoning or repetition (cot_quality)
            cats = [str(ex.row.get("category_name", "")) for ex in examples]
            row["cot_quality"] = cot_quality([r.text for r in res], [r.action for r in res], cats)
        out["with_cot" if use_cot else "without_cot"] = row
    if len(modes) == 2:
        w, wo = out["with_cot"], out["without_cot"]
        out["cot_effect"] = {
            "dir_acc_gain": w["dir_acc"] - wo["dir_acc"],
            "full_acc_gain": w["full_acc"] - wo["full_acc"],
            "ms_per_object_cost": w["ms_per_object"] - wo["ms_per_object"],
        }
    return out

"""The report's VLM section: the recipe the tiny Qwen3-VL trained with, its val accuracy with and
without the CoT, whether its CoT is reasoning or repetition, and the paper's ablation table at
tiny scale beside the paper's numbers (metrics/vlm_stage2.json, metrics/vlm_ablation.json)."""

from __future__ import annotations

from .html import esc, missing, num, table

QUALITY = (  # cot_quality key -> the column's label
    ("distinct_sentence_share", "distinct sentences"),
    ("repetitive_share", "looping answers"),
    ("validator_pass_rate", "validator pass"),
    ("agreement_rate", "CoT agrees with Action"),
)


def pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def trained_cot_share(s2: dict) -> float:
    """The share of Stage 2's examples that carried a CoT (1 for metrics from before the bare-answer count)."""
    data = s2.get("data") or {}
    n = data.get("examples") or data.get("used") or 0
    return 1.0 - data.get("action_only", 0) / n if n else 1.0


def answer_form(s2: dict) -> str:
    share = trained_cot_share(s2)
    if share <= 0:
        return "the bare Action line on every sample (no CoT: vlm.stage2.cot_share 0 of the recipe)"
    if share < 1:
        return f"the CoT + Action line on {100 * share:.0f} % of the samples, the bare Action line on the rest"
    return "the CoT + Action line on every sample"


def training_table(s2: dict) -> str:
    ev = s2.get("eval") or {}
    rows = []
    for key, label in (("with_cot", "with CoT"), ("without_cot", "Action tokens only")):
        r = ev.get(key)
        if not r:
            continue
        q = r.get("cot_quality") or {}
        rows.append(
            [label, pct(r["dir_acc"]), pct(r["full_acc"]), num(round(r["ms_per_object"], 1)), esc(r["n"])]
            + [pct(q.get(k)) for k, _ in QUALITY]
        )
    header = ["decoding", "DirAcc", "FullAcc", "ms / object", "n"] + [lbl for _, lbl in QUALITY]
    return table(header, rows)


def ablation_table(ab: dict) -> str:
    rows = []
    for name, r in ab["rows"].items():
        paper = r.get("paper")
        rows.append(
            [
                f"<b>{esc(name)}</b>",
                f"{num(r['DirAcc'])} ± {num(r['DirAcc_sd'])}",
                f"{num(r['FullAcc'])} ± {num(r['FullAcc_sd'])}",
                " / ".join(num(s["DirAcc"]) for s in r["seeds"].values()),
                f"{paper[0]} / {paper[1]}" if paper else "–",
            ]
        )
    order = [
        [
            esc(o["claim"]),
            ", ".join(f"{d:+.1f}" for d in o["diff_per_seed"]),
            "yes" if o["holds_every_seed"] else ("on the mean only" if o["holds_on_mean"] else "no"),
        ]
        for o in ab["orderings"]
    ]
    b = ab["budget"]
    return (
        f"<h3>The paper's ablation table at tiny scale</h3><p>Each row changes one choice of the "
        f"{esc(ab.get('recipe', ''))} recipe and trains stage 1 ({esc(b['stage1_steps'])} steps) + stage 2 "
        f"({esc(b['stage2_steps'])} steps of {esc(b['batch_size'])} at lr {esc(b.get('stage2_lr', 'not recorded'))}) "
        f"per seed {esc(b['seeds'])}; DirAcc / FullAcc "
        f"(%, mean ± sd over seeds) on the same {esc(b['val_samples'])} val samples. The paper's numbers are its "
        "8B model's (Table 'Ablation studies across three design dimensions'; its default freezes the vision tower, "
        "which a random-init model has no reason to do). "
        + esc(ab.get("label", ""))
        + "</p>"
        + table(["row", "DirAcc", "FullAcc", "DirAcc per seed", "paper (DirAcc / FullAcc)"], rows)
        + cot_quality_lines(ab)
        + "<p>The paper's orderings, checked at tiny scale (difference per seed; an ordering holds only where "
        "every seed shows it):</p>" + table(["ordering", "difference per seed", "holds at tiny scale"], order)
    )


def cot_quality_lines(ab: dict) -> str:
    """The CoT quality of every row decoded with its CoT, mean over its seeds (the ablation's `with_cot`)."""
    out = []
    for name, r in ab["rows"].items():
        qs = [s["cot_quality"] for s in r["seeds"].values() if s.get("cot_quality")]
        if qs:
            cells = ", ".join(f"{lbl} {pct(sum(q[k] for q in qs) / len(qs))} %" for k, lbl in QUALITY)
            out.append(f"<p>The CoT of row <b>{esc(name)}</b> (mean over {len(qs)} seeds): {esc(cells)}.</p>")
    return "".join(out)


def vlm_section(s2: dict | None, ab: dict | None, s2cot: dict | None = None) -> str:
    if s2 is None:
        return missing("metrics/vlm_stage2.json")
    recipe = s2.get("recipe") or "not recorded in this metrics file (see the run folder's run.json)"
    head = (
        f"<p>{esc(s2.get('label', ''))}. Recipe: <b>{esc(recipe)}</b> (vlm.recipe; the tiny model's "
        "from-scratch recipe trains the vision tower on 128 px crops, docs/scaling.md). Stage 2 "
        f"trains {esc(answer_form(s2))}: "
        f"{esc(s2.get('steps'))} steps at lr {esc(s2.get('lr', 'not recorded'))} in "
        f"{esc(s2.get('train_s', 'not recorded'))} s, {num(round(s2.get('samples_per_s') or 0.0, 1))} samples/s, loss "
        f"{num(round(s2.get('loss_first') or 0.0, 3))} → {num(round(s2.get('loss_last') or 0.0, 3))}. "
        "Val accuracy through the inference path, and whether the generated CoT is reasoning: the share "
        "of distinct sentences, of answers looping a 4-gram, of answers passing the CoT stage's validator "
        "rules, and of answers whose CoT states the Action line's direction (a model trained without the CoT "
        "is decoded with one too, to show what it then writes).</p>"
    )
    twin = (
        "<h3>Its CoT twin (stage train_stage2_cot: the same recipe, every sample trained on its CoT)</h3><p>"
        f"{esc(s2cot.get('steps'))} steps at lr {esc(s2cot.get('lr', 'not recorded'))} in "
        f"{esc(s2cot.get('train_s', 'not recorded'))} s, loss {num(round(s2cot.get('loss_first') or 0.0, 3))} → "
        f"{num(round(s2cot.get('loss_last') or 0.0, 3))}.</p>" + training_table(s2cot)
        if s2cot
        else ""
    )
    return head + training_table(s2) + twin + (ablation_table(ab) if ab else missing("metrics/vlm_ablation.json"))


__all__ = ["answer_form", "trained_cot_share", "vlm_section"]

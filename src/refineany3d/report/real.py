"""The report's real-data section: the decision model trained on synthetic + real annotations
against its synthetic-only twin, on held-out real frames and the synthetic Standard split
(metrics/real_training.json, stage train_real), with the references scored on the same objects."""

from __future__ import annotations

from .html import esc, missing, table

SPLITS = (("real_test", "real test frames"), ("standard", "synthetic Standard"))


def one(x, signed: bool = False) -> str:
    return "–" if x is None else (f"{x:+.1f}" if signed else f"{x:.1f}")


def row_cells(r: dict) -> list[str]:
    return [f"{one(r[s]['DirAcc'])} / {one(r[s]['FullAcc'])}" for s, _ in SPLITS]


def twins_table(rt: dict) -> str:
    rows = [[f"<b>{esc(name)}</b>"] + row_cells(r) for name, r in rt["rows"].items()]
    header = ["model"] + [f"{label} DirAcc / FullAcc" for _, label in SPLITS]
    return table(header, rows)


def paired_table(rt: dict) -> str:
    rows = []
    for twin, per_seed in rt["paired_minus_synthetic_DirAcc"].items():
        for seed, per in per_seed.items():
            cells = [
                f"{one(c['delta'], True)} [{one(c['lo'], True)}, {one(c['hi'], True)}]"
                for c in (per[s] for s, _ in SPLITS)
            ]
            rows.append([f"<b>{esc(twin)}</b>", esc(seed)] + cells + [esc(per["real_test"]["objects"])])
    verdicts = [[f"<b>{esc(t)}</b>", esc(v)] for t, v in rt["verdicts"].items()]
    header = ["twin", "seed"] + [f"− synthetic twin, DirAcc, {label}" for _, label in SPLITS] + ["real objects"]
    return table(header, rows, left=2) + table(["twin", "verdict on the real test frames"], verdicts)


def heldout_table(ho: dict | None) -> str:
    if ho is None:
        return missing("metrics/heldout.json")
    rows = [
        [f"<b>{esc(k)}</b>", one(v["DirAcc"]), one(v["FullAcc"]), esc(v["n"])]
        for k, v in ho["rows"]["nuscenes"].items()
    ]
    return (
        f"<h3>Held-out real check: nuScenes ({esc(ho['accounting']['objects'])} objects), scored once</h3>"
        "<p>Never tuned on. nuScenes has no hand-drawn 2D boxes, so geometric fitting is handed the GT box's own "
        "projection here: an oracle, not a comparison.</p>" + table(["backend", "DirAcc", "FullAcc", "n"], rows)
    )


def real_training_section(rt: dict | None, ho: dict | None = None) -> str:
    if rt is None:
        return missing("metrics/real_training.json")
    b, acc = rt["budget"], rt["accounting"]
    n_std = acc["standard"].get("scored_objects", acc["standard"]["objects"])
    srcs = ", ".join(esc(s["dataset"]) for s in rt["sources"])
    return (
        f"<p>{esc(rt['note'])}. Real sources: {srcs}, run through the same filter, semantic filter, perturb "
        f"and CoT stages as the synthetic data. Budget per twin: {esc(b['epochs'])} epochs of "
        f"{esc(b['samples_per_epoch'])} samples. Test: {esc(acc['real_test']['objects'])} objects of held-out real "
        f"frames ({esc(acc['real_test']['samples'])} samples) and {esc(n_std)} "
        "synthetic Standard objects; references on the same samples: geometric fitting (handed the GT 2D box) and "
        "the pipeline's full-budget synthetic model.</p>"
        + twins_table(rt)
        + "<p>Each twin minus the synthetic-only twin of the same seed: paired object bootstrap (95 % CI); a "
        "gain counts only where every seed's CI is above 0. Variants (synthetic only, sim-to-real "
        f"augmentation): {esc(rt.get('variants', {}))}.</p>" + paired_table(rt) + heldout_table(ho)
    )


__all__ = ["real_training_section"]

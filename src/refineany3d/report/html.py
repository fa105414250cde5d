"""HTML helpers of the report: escaping, numbers, tables, images, sections (cells are HTML)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path


def load(metrics_dir: Path, name: str) -> dict | None:
    p = metrics_dir / name
    return json.loads(p.read_text()) if p.is_file() else None


def load_refine3d(metrics_dir: Path) -> tuple[dict | None, dict | None]:
    """refine3d.json and refine3d_confusion.json with the rows of the CoT stage (evaluate_refine3d_cot:
    refine3d_cot*.json, same splits and seed) and of the visual gain heads (evaluate_visual_head's
    `refine3d` and `refine3d_plans`, same splits and seed) appended: one Refine3D table."""
    table, conf = load(metrics_dir, "refine3d.json"), load(metrics_dir, "refine3d_confusion.json")
    cot, cot_conf = load(metrics_dir, "refine3d_cot.json"), load(metrics_dir, "refine3d_cot_confusion.json")
    ev = load(metrics_dir, "visual_head_eval.json") or {}
    for vh in (ev.get("refine3d"), ev.get("refine3d_plans")):
        if table is not None and vh:
            table = {**table, vh["backend"]: vh["splits"]}
    if table is None or cot is None:
        return table, conf
    conf = dict(conf or {})
    conf["backends"] = {**conf.get("backends", {}), **(cot_conf or {}).get("backends", {})}
    conf["skipped_backends"] = list(conf.get("skipped_backends") or []) + list(
        (cot_conf or {}).get("skipped_backends") or []
    )
    return {**table, **cot}, conf


def esc(x) -> str:
    return html.escape(str(x))


def num(x, signed: bool = False) -> str:
    if x is None:
        return "–"
    if signed:
        cls = "pos" if x > 0 else "neg" if x < 0 else ""
        return f'<span class="{cls}">{x:+.2f}</span>'
    return f"{x:.2f}" if isinstance(x, float) else esc(x)


def table(header: list[str], rows: list[list[str]], left: int = 1) -> str:
    """An HTML table; the first `left` columns are left-aligned; cells are already HTML."""
    th = "".join(f'<th class="{"l" if i < left else ""}">{esc(h)}</th>' for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(r)) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{th}</tr>{body}</table>"


def img(data: bytes, alt: str, cls: str = "fig") -> str:
    return f'<img class="{cls}" alt="{esc(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}"><h2>{esc(title)}</h2>{body}</section>'


def missing(name: str) -> str:
    return f'<p class="missing">Not run: <code>{esc(name)}</code> is missing (run <code>dvc repro</code>).</p>'


__all__ = ["esc", "img", "load", "missing", "num", "section", "table"]


def ranked_closed_set(cs: dict | None, *extra: dict | None, lead: str | None = None) -> dict | None:
    """closed_set.json with the rows of other stages' closed-set runs (e.g. detbox_eval.json's
    `closed_set`, same test files and bootstrap) added, every row ordered by test ΔAP3D, best first,
    except the rows of the `lead` backend (the val-chosen one, `best_val_backend`), which come first."""
    if cs is None:
        return None
    rows = list(cs["backends"].items()) + [(f"extra:{i}", e) for i, e in enumerate(extra) if e]
    rows.sort(key=lambda kv: (str(kv[1].get("backend")).split(" (")[0] != lead, -kv[1]["delta"]["AP3D"]))
    return {**cs, "backends": dict(rows)}


def visual_head_rows(ev: dict | None) -> list[dict]:
    """evaluate_visual_head's closed-set rows, one per training seed."""
    return list(((ev or {}).get("closed_set") or {}).values())


def best_val_backend(metrics_dir: Path) -> str | None:
    """The new backend with the best val AP3D (seed 0 of each trained head, the fusion's calibration):
    the backend name that leads the closed-set tables. Test numbers play no part."""
    cands = {}
    from ..refine.gainhead import GainHeadDecider

    gh, vh, fu = (load(metrics_dir, f) for f in ("gain_head.json", "visual_head.json", "fusion.json"))
    if gh and gh.get("seeds"):
        cands["gain-head"] = next(iter(gh["seeds"].values()))["val_AP3D_gain_head"]["AP3D"]
    if gh and gh.get("plans_seeds"):
        cands[GainHeadDecider.plans_name] = next(iter(gh["plans_seeds"].values()))["val_AP3D_gain_head"]["AP3D"]
    if vh and vh.get("seeds"):
        cands["gain-head-visual"] = next(iter(vh["seeds"].values()))["val_AP3D_visual_head"]["AP3D"]
    if vh and vh.get("plans_seeds"):
        cands["gain-head-visual-plans"] = next(iter(vh["plans_seeds"].values()))["val_AP3D_visual_head"]["AP3D"]
    val_fusion = ((fu or {}).get("val_AP3D_fusion") or {}).get("AP3D")
    if val_fusion is not None:
        cands["scene-fusion"] = val_fusion
    return max(cands, key=cands.get) if cands else None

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
    refine3d_cot*.json, same splits and seed) appended: one Refine3D table."""
    table, conf = load(metrics_dir, "refine3d.json"), load(metrics_dir, "refine3d_confusion.json")
    cot, cot_conf = load(metrics_dir, "refine3d_cot.json"), load(metrics_dir, "refine3d_cot_confusion.json")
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


def ranked_closed_set(cs: dict | None, *extra: dict | None) -> dict | None:
    """closed_set.json with the rows of other stages' closed-set runs (e.g. detbox_eval.json's
    `closed_set`, same test files and bootstrap) added, every row ordered by ΔAP3D, best first."""
    if cs is None:
        return None
    rows = list(cs["backends"].items()) + [(f"extra:{i}", e) for i, e in enumerate(extra) if e]
    rows.sort(key=lambda kv: -kv[1]["delta"]["AP3D"])
    return {**cs, "backends": dict(rows)}

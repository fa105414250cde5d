"""The end of `make demo`: a short summary a newcomer reads in a minute.

    refineany3d report --demo [--metrics metrics] [--plots plots] [--out reports/index.html] [--extra DIR ...]

It prints the Refine3D table (DirAcc / FullAcc per split, with n), the closed-set result of each
refiner with its bootstrap CI, and the paths of the pictures to open. Only numbers the demo's
size supports are printed: a closed-set row whose CI spans more than CI_TOO_WIDE AP points is
shown as "not resolved at the demo's size", and the auto-label / convergence experiments (whose
retrained detectors get one epoch at this size) are not printed at all: the report has them.
"""

from __future__ import annotations

import json
from pathlib import Path

CI_TOO_WIDE = 20.0  # AP points: a wider 95 % CI means the demo cannot tell the sign


def load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def refine3d_lines(r3: dict) -> list[str]:
    """One row per backend: 'backend  standard 85.2 / 60.1 (n 180)  ...'."""
    splits = sorted({s for cells in r3.values() for s, v in cells.items() if isinstance(v, dict) and "DirAcc" in v})
    order = ["standard", "novel_camera", "novel_category", "kitti_real"]
    splits = [s for s in order if s in splits] + [s for s in splits if s not in order]
    out = ["Refine3D (perturbed GT boxes, first step; DirAcc / FullAcc %, n samples):"]
    width = max(len(b) for b in r3) + 2
    for backend, cells in r3.items():
        row = [
            f"{s} {cells[s]['DirAcc']:.1f} / {cells[s]['FullAcc']:.1f} (n {cells[s]['n']})"
            for s in splits
            if isinstance(cells.get(s), dict) and "DirAcc" in cells[s]
        ]
        out.append(f"  {backend:<{width}}" + "   ".join(row))
    return out


def closed_set_lines(cs: dict) -> list[str]:
    """The detector's test AP3D and each refiner's change with its 95 % CI (or why it is not shown)."""
    out = [
        f"Closed set (the demo detector's test boxes, Omni3D AP3D; {cs['detector']['predictions']} boxes): "
        f"detector {cs['before']['overall']['AP3D']}"
    ]
    for b in cs["backends"].values():
        ci = (b.get("delta_ci") or {}).get("overall") or {}
        lo, hi = ci.get("lo"), ci.get("hi")
        if lo is None or hi is None or hi - lo > CI_TOO_WIDE:
            out.append(f"  {b['backend']}: not resolved at the demo's size (95% CI wider than {CI_TOO_WIDE:g} AP)")
            continue
        after, d = b["after"]["overall"]["AP3D"], b["delta"]["AP3D"]
        out.append(f"  {b['backend']}: {after} ({d:+.2f}, 95% CI [{lo:+.2f}, {hi:+.2f}])")
    return out


def picture_lines(plots: Path, report: Path, extra: list[Path]) -> list[str]:
    out = ["Pictures to open:", f"  report: {report.resolve()}"]
    gallery = plots / "gallery"
    if gallery.is_dir():
        n = len(list(gallery.glob("*.png")))
        out.append(f"  before / after crops ({n}; red = input box, green = refined): {gallery.resolve()}")
    out += [f"  {p.resolve()}" for p in extra if p.exists()]
    return out


def demo_lines(metrics: Path, plots: Path, report: Path, extra: list[Path] | None = None) -> list[str]:
    """The demo's summary, line by line (missing metrics are named, not invented)."""
    out = []
    r3, cs = load(metrics / "refine3d.json"), load(metrics / "closed_set.json")
    out += refine3d_lines(r3) if r3 else [f"Refine3D: {metrics / 'refine3d.json'} missing"]
    out += closed_set_lines(cs) if cs else [f"closed set: {metrics / 'closed_set.json'} missing"]
    out += picture_lines(plots, report, extra or [])
    out.append("Numbers from a few hundred objects: a pipeline demo, not results (those: README, `make repro`).")
    return out


__all__ = ["CI_TOO_WIDE", "demo_lines"]

"""DVC stage `report`: reports/index.html, one self-contained page (tables, matplotlib figures and
the before/after gallery inlined as base64) from the experiments' metrics; prints the headline
numbers and the report's path.

    python -m stages.report [--params params.yaml] --metrics metrics --plots plots --out reports/index.html
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.report.build import build_report, summary_lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--plots", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).report
    path = build_report(args.metrics, args.plots, args.out, cfg.title, cfg.max_categories)
    for line in summary_lines(args.metrics):
        print(f"report: {line}")
    print(f"report: {path.stat().st_size // 1024} KiB -> {path.resolve()}")


if __name__ == "__main__":
    main()

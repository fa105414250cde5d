"""The report (stage `report`, `refineany3d report`): build.py writes the self-contained HTML,
figures.py draws its matplotlib figures.

    refineany3d report [--metrics metrics] [--plots plots] [--out reports/index.html] [--params params.yaml]
    refineany3d report --summary          # print the headline numbers and the report's path only
    refineany3d report --demo             # the demo's short summary (refineany3d.report.demo)
"""

from __future__ import annotations

from pathlib import Path


def add_report(sub) -> None:
    r = sub.add_parser("report", help="build reports/index.html from the experiments' metrics (or print the summary)")
    r.add_argument("--metrics", type=Path, default=Path("metrics"))
    r.add_argument("--plots", type=Path, default=Path("plots"))
    r.add_argument("--out", type=Path, default=Path("reports/index.html"))
    r.add_argument("--params", type=Path, default=Path("params.yaml"), help="for report.title / max_categories")
    r.add_argument("--summary", action="store_true", help="only print the headline numbers and the report's path")
    r.add_argument(
        "--demo", action="store_true", help="print the demo's short summary (Refine3D, closed set, pictures)"
    )
    r.add_argument("--extra", type=Path, nargs="*", default=[], help="more picture folders to list (with --demo)")
    r.set_defaults(func=run_report_cli)


def run_report_cli(args) -> str:
    from .build import build_report, summary_lines

    if args.demo:
        from .demo import demo_lines

        return "\n".join(demo_lines(args.metrics, args.plots, args.out, args.extra))
    if not args.summary:
        from ..config import Params

        cfg = Params.from_yaml(args.params).report if args.params.is_file() else None
        build_report(
            args.metrics,
            args.plots,
            args.out,
            cfg.title if cfg else "RefineAny3D report",
            cfg.max_categories if cfg else 30,
        )
    where = f"report: {args.out.resolve()}" + ("" if args.out.is_file() else " (not built yet: run `dvc repro report`)")
    return "\n".join(summary_lines(args.metrics) + [where])

"""DVC stage `semantic_filter`: judge every row of data/annotations.parquet (params section
`semantic_filter`: heuristic stand-in by default, or an OpenAI-compatible server / a local
checkpoint) and keep the rows that pass the paper's rule.

    python -m stages.semantic_filter [--params params.yaml] --annotations data/annotations.parquet
        [--judged data/judged.parquet] [--rejects data/rejects_semantic.parquet]
        [--metrics metrics/retention_semantic.json] [--run data/semantic_run.json]
        [--examples plots/semantic_examples.png] [--geometric-retention metrics/retention.json]

The openai backend reads its API key from the environment variable named by
`semantic_filter.api_key_env` (fallback OPENAI_API_KEY). Exit status 3 when the judge could not
be reached for some rows (answers so far are cached; rerun), 2 when the server refuses the
request (a 4xx such as an unknown model name).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from refineany3d.config import Params
from refineany3d.curation.judges import JudgeUnavailable, ServerConfigError
from refineany3d.curation.semantic import Outputs, run_semantic_filter


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    d = Outputs()
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--annotations", type=Path, required=True)
    ap.add_argument("--judged", type=Path, default=d.judged)
    ap.add_argument("--rejects", type=Path, default=d.rejects)
    ap.add_argument("--metrics", type=Path, default=d.metrics)
    ap.add_argument("--run", type=Path, default=d.run)
    ap.add_argument("--examples", type=Path, default=d.examples)
    ap.add_argument(
        "--geometric-retention",
        type=Path,
        default=None,
        help="the filter stage's retention JSON, to add the raw column to the table",
    )
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = Params.from_yaml(args.params).semantic_filter
    out = Outputs(args.judged, args.rejects, args.metrics, args.run, args.examples)
    try:
        res = run_semantic_filter(
            cfg, args.annotations, out, geometric_retention=args.geometric_retention, progress=not args.no_progress
        )
    except JudgeUnavailable as exc:
        print(f"semantic_filter: {exc}", file=sys.stderr)
        return 3
    except ServerConfigError as exc:
        print(f"semantic_filter: the judge server refused the request (check base_url / model): {exc}", file=sys.stderr)
        return 2
    t = res["retention"]
    tag = res["judge_backend"] + (", STAND-IN" if res["stand_in"] else "")
    print(
        f"semantic_filter [{tag}]: {res['records_in']} in -> {res['kept']} kept ({t['pct']:.1f}%), "
        f"{res['rejected']} rejected; cache {res['cache']['hits']} hits / {res['cache']['misses']} asked "
        f"-> {args.judged}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

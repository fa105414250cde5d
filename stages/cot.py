"""DVC stage `cot`: a chain-of-thought target per training sample (data/samples.parquet + the crops
in data/crops) -> data/cot.parquet, the cot rejects (data/rejects_cot.parquet), the framing /
recall / action statistics (metrics/cot_stats.json) and the run description (data/cot_run.json).
The backend is params `cot.backend`: `template` (offline stand-ins) or `openai` (two servers).

    python -m stages.cot [--params params.yaml] --samples data/samples.parquet --crops data/crops
        --out data/cot.parquet --rejects data/rejects_cot.parquet --metrics metrics/cot_stats.json
        --run data/cot_run.json --cache data/cache/cot
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.curation.cot import run_cot_stage


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True, help="folder crop_path is relative to")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--rejects", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument(
        "--cache",
        type=Path,
        required=True,
        help="response cache of the openai backend (not a DVC output: survives reruns)",
    )
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).cot
    s = run_cot_stage(cfg, args.samples, args.out, args.rejects, args.metrics, args.run, args.cache, args.crops)
    fr = s["framing_shares"]
    print(
        f"cot: {s['records_in']} samples -> {s['kept']} CoTs, {s['rejected']} rejected "
        f"[{s['captioner_backend']} + {s['composer_backend']}] framing size/enclosure/mixed "
        f"{fr['size']:.3f}/{fr['enclosure']:.3f}/{fr['mixed']:.3f}, recall skipped {s['recall_skip_rate']:.3f} "
        f"-> {args.out}"
    )


if __name__ == "__main__":
    main()

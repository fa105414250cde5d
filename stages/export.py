"""DVC stage `export`: the decision model (CNN stand-in for the VLM) -> ONNX with a dynamic batch
axis, parity-checked against torch on rendered validation samples (the stage FAILS when the max
|logit difference| exceeds export.parity_atol), plus an optional int8 dynamically quantised copy
with its accuracy change -> models/decision.onnx, models/decision.int8.onnx, metrics/export.json.

    python -m stages.export [--params params.yaml] --model models/decision --samples data/samples.parquet
        --crops data/crops --out models/decision.onnx --int8-out models/decision.int8.onnx
        --metrics metrics/export.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from refineany3d.config import Params
from refineany3d.decision.export import ParityError, export_decision


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--samples", type=Path, required=True)
    ap.add_argument("--crops", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--int8-out", type=Path, required=True)
    ap.add_argument("--metrics", type=Path, required=True)
    args = ap.parse_args()
    try:
        r = export_decision(
            Params.from_yaml(args.params).export,
            args.model,
            args.samples,
            args.out,
            args.int8_out,
            args.metrics,
            args.crops,
        )
    except ParityError as e:
        print(f"export: FAILED: {e}", file=sys.stderr)
        return 1
    q = r.get("int8")
    q_text = (
        (
            f"; int8: DirAcc {q['DirAcc']:.1f} ({q['DirAcc_change']:+.1f}) FullAcc {q['FullAcc']:.1f} "
            f"({q['FullAcc_change']:+.1f}) -> {q['path']}"
        )
        if q
        else ""
    )
    print(
        f"export: parity max |dlogit| {r['parity']['max_abs_diff']:.2e} <= {r['parity']['atol']:g} on "
        f"{r['parity']['samples']} samples; float DirAcc {r['float']['DirAcc']:.1f} FullAcc {r['float']['FullAcc']:.1f}"
        f" -> {args.out}{q_text}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""DVC stage `data`: render the embedded synthetic Omni3D-format dataset (params section `data`).

    python -m stages.data [--params params.yaml] --out data/omni3d

Writes OUT/Omni3D/<Name>_<split>.json, the images and depth maps under OUT, and
OUT/synth_stats.json (see docs/synthetic.md). Same as
`refineany3d synth --out OUT --preset P --images N --seed S --workers W` with the params' values.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refineany3d.config import Params
from refineany3d.synth import generate, resolve_preset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    cfg = Params.from_yaml(args.params).data
    summary = generate(args.out, resolve_preset(cfg.preset, cfg.images), seed=cfg.seed, workers=cfg.workers)
    print(summary.line())


if __name__ == "__main__":
    main()

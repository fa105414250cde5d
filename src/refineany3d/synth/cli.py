"""`refineany3d synth`: write the embedded synthetic Omni3D-format benchmark.

    refineany3d synth --out ROOT [--images N] [--seed S] [--preset tiny|demo|full] [--workers W]
                      [--regimes street,room,tabletop] [--quiet]

N is the number of scenes per sub-dataset (train + val + test; default: the preset's). The
layout, splits and field definitions are in docs/synthetic.md.
"""

from __future__ import annotations

from pathlib import Path

from .catalog import REGIMES
from .presets import PRESETS, SynthError, resolve_preset


def add_synth(sub) -> None:
    """Register `refineany3d synth` on the CLI's subparsers."""
    s = sub.add_parser("synth", help="render the embedded synthetic Omni3D-format benchmark (docs/synthetic.md)")
    s.add_argument("--out", type=Path, required=True, help="dataset root: ROOT/Omni3D/<Name>_<split>.json + images")
    s.add_argument("--images", type=int, help="scenes per sub-dataset, all splits (default: the preset's)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--preset", choices=sorted(PRESETS), default="demo", help="image size and split plan")
    s.add_argument("--workers", type=int, default=2, help="render processes (output does not depend on it)")
    s.add_argument("--regimes", default=",".join(REGIMES), help="comma-separated subset of " + ",".join(REGIMES))
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=run_synth)


def run_synth(args) -> str:
    """Validate the arguments, generate, return the one-line summary."""
    from .writer import generate

    if args.images is not None and args.images < 0:
        raise SynthError(f"--images must be >= 0, got {args.images}")
    if args.seed < 0:
        raise SynthError(f"--seed must be >= 0, got {args.seed}")
    preset = resolve_preset(args.preset, args.images)
    regimes = tuple(r.strip() for r in args.regimes.split(",") if r.strip())
    summary = generate(args.out, preset, seed=args.seed, workers=args.workers, regimes=regimes, progress=not args.quiet)
    return summary.line()

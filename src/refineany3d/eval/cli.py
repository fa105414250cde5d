"""`refineany3d eval ...`: the evaluators' subcommands (registered by refineany3d.cli.build_parser).

refineany3d eval omni3d --gt A_test.json [B_test.json ...] --pred results.json --out ap.json
    [--categories car,chair] [--group Omni3D_In=SynthRoom,SynthTabletop ...] [--proximity SUNRGBD,Objectron]
refineany3d eval kitti --gt training/label_2 --pred results/data --out ap.json
    [--split ImageSets/val.txt] [--classes Car,Pedestrian,Cyclist] [--overlaps strict|loose] [--missing-pred empty]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import DataError


def add_eval(sub) -> None:
    """Add the `eval` group (omni3d, kitti) to the top-level subparsers."""
    ev = sub.add_parser("eval", help="evaluate predictions: Omni3D AP3D, KITTI AP").add_subparsers(
        dest="what", required=True
    )
    o = ev.add_parser("omni3d", help="Omni3D AP3D (per dataset and pooled) of an Omni3D results JSON")
    o.add_argument("--gt", type=Path, nargs="+", required=True, help="Omni3D dataset JSONs (one per split)")
    o.add_argument("--pred", type=Path, required=True, help="Omni3D results JSON (global category ids)")
    o.add_argument("--out", type=Path, required=True)
    o.add_argument("--categories", help="comma-separated evaluated class names (default: the 50 Omni3D classes)")
    o.add_argument(
        "--group",
        action="append",
        metavar="NAME=DS1,DS2",
        help="a pooled summary row over these dataset names (info.name); repeat; replaces the "
        "default Omni3D / Omni3D_In / Omni3D_Out rows of the real Omni3D datasets",
    )
    o.add_argument(
        "--proximity",
        help="comma-separated substrings of dataset names that use the proximity " "rule (default: Objectron,SUNRGBD)",
    )
    o.add_argument(
        "--no-zero-id-quirk",
        action="store_true",
        help="count a match to a GT with annotation id 0 as a match (pycocotools does not)",
    )
    o.set_defaults(func=run_eval_omni3d)
    k = ev.add_parser("kitti", help="official KITTI AP (bbox / BEV / 3D, R40 and R11) of a result folder")
    k.add_argument("--gt", type=Path, required=True, help="GT label_2 folder")
    k.add_argument("--pred", type=Path, required=True, help="result folder (16-column KITTI rows)")
    k.add_argument("--out", type=Path, required=True)
    k.add_argument("--split", type=Path, help="frame id list (default: every GT label file)")
    k.add_argument("--classes", default="Car,Pedestrian,Cyclist")
    k.add_argument(
        "--overlaps",
        choices=("strict", "loose"),
        default="strict",
        help="strict: Car 0.7, Pedestrian/Cyclist 0.5 (official); loose: BEV/3D 0.5/0.25/0.25",
    )
    k.add_argument(
        "--missing-pred",
        choices=("error", "empty"),
        default="error",
        help="a frame without a result file: an error (as the devkit) or no detections",
    )
    k.set_defaults(func=run_eval_kitti)


def _names(text: str | None) -> tuple[str, ...] | None:
    return None if text is None else tuple(n.strip() for n in text.split(",") if n.strip())


def parse_groups(specs: list[str] | None) -> dict[str, tuple[str, ...]] | None:
    """['Omni3D_In=SynthRoom,SynthTabletop', ...] -> {'Omni3D_In': ('SynthRoom', 'SynthTabletop')}."""
    if not specs:
        return None
    out = {}
    for spec in specs:
        name, sep, members = spec.partition("=")
        if not sep or not name.strip() or not _names(members):
            raise DataError("--group", spec, "expected NAME=DATASET[,DATASET...]")
        out[name.strip()] = _names(members)
    return out


def omni3d_params(args: argparse.Namespace):
    from .omni3d_rules import Omni3DEvalParams, Omni3DFilter

    try:
        filt = Omni3DFilter(category_names=_names(args.categories)) if args.categories else Omni3DFilter()
    except ValueError as e:
        raise DataError("--categories", args.categories, str(e)) from None
    kwargs = {"filter": filt, "zero_id_quirk": not args.no_zero_id_quirk}
    groups = parse_groups(args.group)
    if groups is not None:
        kwargs["groups"] = groups
    if args.proximity is not None:
        kwargs["proximity_datasets"] = _names(args.proximity)
    return Omni3DEvalParams(**kwargs)


def run_eval_omni3d(args: argparse.Namespace) -> str:
    from .omni3d import evaluate_omni3d_files

    result = evaluate_omni3d_files(args.gt, args.pred, args.out, omni3d_params(args))
    o = result["overall"]
    dropped = sum(d["predictions"]["dropped_category_not_in_dataset"] for d in result["counts"]["datasets"].values())
    return (
        f"eval omni3d: {len(result['per_dataset'])} datasets, {result['counts']['predictions']} predictions "
        f"({dropped} of classes outside their dataset, dropped): AP3D {_fmt(o['AP3D'])} "
        f"AP3D@15 {_fmt(o['AP3D@15'])} AP3D@25 {_fmt(o['AP3D@25'])} AP3D@50 {_fmt(o['AP3D@50'])} -> {args.out}"
    )


def run_eval_kitti(args: argparse.Namespace) -> str:
    from .kitti import KittiEvalParams, evaluate_kitti_folders

    try:
        params = KittiEvalParams(classes=_names(args.classes), overlap_set=args.overlaps)
    except ValueError as e:
        raise DataError("--classes", args.classes, str(e)) from None
    result, folders = evaluate_kitti_folders(args.gt, args.pred, args.out, args.split, params, args.missing_pred)
    rows = [f"{c} 3d_R40 moderate {_fmt(r['3d_R40']['moderate'])}" for c, r in result.items()]
    skipped = [c for c in params.classes if c not in result]
    notes = [
        f"{len(folders.pred_missing)} frames without a result file read as empty" if folders.pred_missing else "",
        f"{len(folders.pred_not_evaluated)} result files of other frames not evaluated"
        if folders.pred_not_evaluated
        else "",
        f"not evaluated (no detection of the class): {','.join(skipped)}" if skipped else "",
    ]
    notes = "; ".join(n for n in notes if n)
    return (
        f"eval kitti: {len(folders.frames)} frames; {'; '.join(rows) or 'no class evaluated'}"
        f"{'; ' + notes if notes else ''} -> {args.out}"
    )


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"

"""`refineany3d` command line. Each subcommand is a thin wrapper over a library function.

    refineany3d convert kitti ROOT --out FILE.json          KITTI folder -> Omni3D dataset JSON
    refineany3d convert kitti-results DIR --dataset F --out P.json   KITTI result txt -> Omni3D results
    refineany3d convert to-kitti --dataset F [--pred P.json] --out DIR   Omni3D -> KITTI label/result txt
    refineany3d viz --dataset F --image-root D [--pred P] --out DIR      wireframe PNGs
    refineany3d synth --out ROOT [--images N] [--seed S] [--preset tiny|demo|full]   synthetic Omni3D benchmark
    refineany3d eval omni3d --gt F.json [F.json ...] --pred P.json --out AP.json   Omni3D AP3D
    refineany3d eval kitti --gt LABEL_DIR --pred RESULT_DIR [--split LIST] --out AP.json  KITTI AP
    refineany3d refine --pred P.json|DIR --dataset F --image-root D --model M --out P'.json|DIR   depth refinement
    refineany3d bench refine3d --dataset F --image-root D --model M --out R.json              Refine3D benchmark
    refineany3d report [--summary]                                     reports/index.html / headline numbers

Exit status: 0 done; 2 bad input or arguments (the message names the file and the record, or
the argument); 130 interrupted (Ctrl-C); 1 an internal error (a bug: one line, and the traceback
with REFINEANY3D_DEBUG=1). No output path may be an input (refineany3d.cliargs). Messages show
URLs with their password redacted.
"""

from __future__ import annotations

import argparse
import os
import pickle
import signal
import sys
from pathlib import Path

from .cliargs import check_paths, positive_int
from .errors import RefineAny3DError, redact_url
from .plugins import COMMAND_GROUP, installed, resolve

# subcommand -> "module:function" that adds its parser to the subparsers (and sets func=): the one
# way a command is registered; an installed plug-in adds its own through the entry points group
# refineany3d.commands (refineany3d.plugins), or a caller through register_command.
COMMANDS: dict[str, str] = {
    "convert": "refineany3d.cli:add_convert",
    "viz": "refineany3d.cli:add_viz",
    "refine": "refineany3d.refine.predictions:add_refine",
    "bench": "refineany3d.experiments.refine3d:add_bench",
    "eval": "refineany3d.eval.cli:add_eval",
    "synth": "refineany3d.synth.cli:add_synth",
    "report": "refineany3d.report:add_report",
}


def register_command(name: str, target: str) -> None:
    """Add a subcommand: target = "module:function", function(subparsers) adds the parser."""
    if name in COMMANDS:
        raise ValueError(f"command {name!r} is already registered")
    COMMANDS[name] = target


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="refineany3d", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for target in {**installed(COMMAND_GROUP), **COMMANDS}.values():  # built-ins win a name clash
        resolve(target)(sub)
    return parser


def add_convert(sub) -> None:
    conv = sub.add_parser("convert", help="convert between KITTI and Omni3D formats").add_subparsers(
        dest="what", required=True
    )
    k = conv.add_parser("kitti", help="KITTI-layout folder (ROOT/training/{image_2,label_2,calib}) -> Omni3D JSON")
    k.add_argument("root", type=Path)
    k.add_argument("--out", type=Path, required=True)
    k.add_argument("--split", default="training")
    k.add_argument(
        "--cam-offset",
        choices=("p2", "none"),
        default="p2",
        help="camera-2 offset delta added to KITTI locations: p2 = K^-1 P2[:,3] (default), none = 0",
    )
    k.add_argument("--dataset-id", type=int, default=0)
    k.add_argument("--name", default="KITTI")
    k.add_argument("--image-id-offset", type=int, default=0, help="image id = offset + int(frame stem)")
    k.set_defaults(func=run_convert_kitti)
    r = conv.add_parser("kitti-results", help="KITTI result folder -> Omni3D results JSON")
    r.add_argument("result_dir", type=Path)
    r.add_argument("--dataset", type=Path, required=True, help="the converted dataset JSON (for image ids, offsets)")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument(
        "--only-dataset-frames",
        action="store_true",
        help="leave out (and count) result files of frames that are not in the dataset",
    )
    r.set_defaults(func=run_convert_results)
    t = conv.add_parser("to-kitti", help="Omni3D dataset (and optional results) -> KITTI label_2 / result txt")
    t.add_argument("--dataset", type=Path, required=True)
    t.add_argument("--pred", type=Path, help="Omni3D results JSON; written as KITTI results instead of GT labels")
    t.add_argument("--out", type=Path, required=True)
    t.set_defaults(func=run_to_kitti)


def add_viz(sub) -> None:
    v = sub.add_parser("viz", help="draw GT (solid) and predicted (dashed) 3D boxes as wireframes")
    v.add_argument("--dataset", type=Path, required=True)
    v.add_argument("--image-root", type=Path, required=True)
    v.add_argument("--pred", type=Path)
    v.add_argument("--out", type=Path, required=True)
    v.add_argument("--min-score", type=float, default=0.0)
    v.add_argument("--max-images", type=positive_int)
    v.set_defaults(func=run_viz)


def run_convert_kitti(args) -> str:
    from .io import kitti_root_to_omni3d, save_omni3d

    ds = kitti_root_to_omni3d(args.root, args.split, args.cam_offset, args.dataset_id, args.name, args.image_id_offset)
    save_omni3d(ds, args.out)
    n3d = sum(a["valid3D"] for a in ds.annotations)
    return f"convert kitti: {len(ds.images)} images, {len(ds.annotations)} annotations ({n3d} with 3D) -> {args.out}"


def run_convert_results(args) -> str:
    from .io import kitti_results_dir_to_predictions, load_omni3d, save_results

    preds, other = kitti_results_dir_to_predictions(
        args.result_dir, load_omni3d(args.dataset), args.only_dataset_frames
    )
    save_results(preds, args.out)
    left_out = f", {len(other)} result files of other frames left out ({' '.join(other)})" if other else ""
    return f"convert kitti-results: {len(preds)} predictions{left_out} -> {args.out}"


def run_to_kitti(args) -> str:
    from .io.export_kitti import write_kitti_folder

    n_files, n_rows = write_kitti_folder(args.dataset, args.out, args.pred)
    return f"convert to-kitti: {n_rows} rows in {n_files} files -> {args.out}"


def run_viz(args) -> str:
    from .io import load_omni3d, load_results
    from .viz import visualize_dataset

    ds = load_omni3d(args.dataset, image_root=args.image_root)
    preds = load_results(args.pred)[0] if args.pred else None
    written = visualize_dataset(ds, args.image_root, args.out, preds, args.min_score, args.max_images)
    return f"viz: {len(written)} pictures -> {args.out}"


# Errors on user input: the project's own (DataError names file and record), and what the
# standard library and readers raise on a bad file or value (not found, a folder for a file,
# undecodable bytes, a bad pickle). They end in exit 2 with one line, never a traceback.
USER_ERRORS = (RefineAny3DError, OSError, ValueError, EOFError, pickle.UnpicklingError)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = "refineany3d " + " ".join(
        str(getattr(args, k)) for k in ("command", "what", "bench") if getattr(args, k, None)
    )
    try:
        check_paths(args)
        print(args.func(args))
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not interrupt the shutdown
        print(f"{prog}: interrupted", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # the interpreter's own shutdown can report an interrupt that reached a native library
        # (numba, OpenCV) as death by SIGINT; the command's files are already cleaned up, so leave now
        os._exit(130)
    except USER_ERRORS as e:
        if os.environ.get("REFINEANY3D_DEBUG"):
            raise
        print(f"{prog}: error: {redact_url(error_text(e))}", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - a bug: one line instead of a traceback, unless asked for
        if os.environ.get("REFINEANY3D_DEBUG"):
            raise
        print(
            f"{prog}: internal error (a bug, please report it; REFINEANY3D_DEBUG=1 shows the traceback): "
            f"{type(e).__name__}: {redact_url(e)}",
            file=sys.stderr,
        )
        return 1
    return 0


def error_text(e: BaseException) -> str:
    """The message of an error; for one the project did not raise itself, with its kind (and the
    file an OSError names instead), e.g. `x.json: No such file or directory`."""
    if isinstance(e, RefineAny3DError):
        return str(e)
    if isinstance(e, OSError) and e.filename is not None:
        return f"{e.filename}: {e.strerror or type(e).__name__}"
    return f"{type(e).__name__}: {e}"


if __name__ == "__main__":
    sys.exit(main())

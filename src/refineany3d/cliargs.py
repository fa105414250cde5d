"""The argument layer every `refineany3d` subcommand shares: bounded integers, and the check
that no output path can overwrite (or land inside) an input.

Each subcommand's path arguments have a role (PATH_ROLES, keyed by the subcommand):

* ``file``  an input file: an output may not be the same file.
* ``tree``  an input folder whose files are all read (a KITTI label/result folder, the metrics
  folder): an output may not be the folder or anything inside it.
* ``root``  a folder the input files are looked up under (``--image-root``): an output may not be
  the folder itself; inside it is allowed (Omni3D keeps its JSONs under the image root).
* ``kitti`` the ROOT of ``convert kitti``: a ``root``, and ROOT/<split> is a ``tree``.
* ``any``   a file or a folder, whichever exists (``refine --pred``, a ``--model`` path): a file
  input, or a tree input when it is a folder; nothing when it does not exist (a backend name).
* ``out:file`` / ``out:dir`` / ``out:auto``  an output file, folder, or (``refine --out``) a file
  when it ends in .json and a folder otherwise. A file output may not be an existing folder, a
  folder output not an existing file, and two outputs may not be the same path.

`check_paths(args)` runs before the subcommand and raises UsageError (exit 2) naming both
arguments. Paths are compared resolved (symlinks followed), and by inode where both exist.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .errors import RefineAny3DError


class UsageError(RefineAny3DError, ValueError):
    """Arguments that cannot work together (an output onto an input, a file where a folder goes)."""


def at_least(minimum: int):
    """An argparse `type`: an int >= minimum, else argparse's own usage error (exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


positive_int = at_least(1)
non_negative_int = at_least(0)


def unit_interval(text: str) -> float:
    """An argparse `type`: a float in (0, 1) (a detector score), else argparse's usage error (exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must lie in (0, 1), got {value}")
    return value


PATH_ROLES: dict[tuple[str, ...], dict[str, str]] = {
    ("convert", "kitti"): {"root": "kitti", "out": "out:file"},
    ("convert", "kitti-results"): {"result_dir": "tree", "dataset": "file", "out": "out:file"},
    ("convert", "to-kitti"): {"dataset": "file", "pred": "file", "out": "out:dir"},
    ("viz",): {"dataset": "file", "image_root": "root", "pred": "file", "out": "out:dir"},
    ("refine",): {
        "pred": "any",
        "dataset": "file",
        "image_root": "root",
        "model": "any",
        "out": "out:auto",
        "trace": "out:file",
        "viz": "out:dir",
    },
    ("bench", "refine3d"): {
        "dataset": "file",
        "image_root": "root",
        "model": "any",
        "params": "file",
        "out": "out:file",
    },
    ("eval", "omni3d"): {"gt": "file", "pred": "file", "out": "out:file"},
    ("eval", "kitti"): {"gt": "tree", "pred": "tree", "split": "file", "out": "out:file"},
    ("synth",): {"out": "out:dir"},
    ("report",): {"metrics": "tree", "plots": "tree", "params": "file", "out": "out:file"},
}


def command_key(args: argparse.Namespace) -> tuple[str, ...]:
    sub = getattr(args, "what", None) or getattr(args, "bench", None)
    return (args.command, sub) if sub else (args.command,)


def flag(dest: str) -> str:
    return dest if dest in ("root", "result_dir") else "--" + dest.replace("_", "-")


def _resolved(p: Path) -> Path:
    return Path(os.path.realpath(p))


def _same(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return _resolved(a) == _resolved(b)


def _inside(child: Path, folder: Path) -> bool:
    c, f = _resolved(child), _resolved(folder)
    return c != f and f in c.parents


def input_paths(args: argparse.Namespace, roles: dict[str, str]) -> list[tuple[str, Path, str]]:
    """(flag, path, 'file' | 'tree' | 'root') of every input argument given."""
    out = []
    for dest, role in roles.items():
        if role.startswith("out:"):
            continue
        values = getattr(args, dest, None)
        for value in values if isinstance(values, list) else [values]:
            if value is None:
                continue
            p = Path(value)
            if role == "kitti":
                out += [(flag(dest), p, "root"), (flag(dest), p / getattr(args, "split", "training"), "tree")]
            elif role == "any":
                if p.is_dir():
                    out.append((flag(dest), p, "tree"))
                elif p.exists():
                    out.append((flag(dest), p, "file"))
            else:
                out.append((flag(dest), p, role))
    return out


def output_paths(args: argparse.Namespace, roles: dict[str, str]) -> list[tuple[str, Path, str]]:
    """(flag, path, 'file' | 'dir') of every output argument given."""
    out = []
    for dest, role in roles.items():
        if not role.startswith("out:") or getattr(args, dest, None) is None:
            continue
        p = Path(getattr(args, dest))
        kind = role[4:]
        if kind == "auto":
            kind = "file" if p.suffix == ".json" else "dir"
        out.append((flag(dest), p, kind))
    return out


def check_paths(args: argparse.Namespace) -> None:
    """Refuse an output equal to an input, inside an input folder that is read whole, of the
    wrong kind (a file output onto a folder, a folder output onto a file), or shared by two outputs."""
    roles = PATH_ROLES.get(command_key(args))
    if not roles:
        return
    inputs, outputs = input_paths(args, roles), output_paths(args, roles)
    for oflag, out, kind in outputs:
        for iflag, inp, ikind in inputs:
            if _same(out, inp):
                raise UsageError(f"{oflag} {out} is the input {iflag}: it would be overwritten; write elsewhere")
            if ikind == "tree" and _inside(out, inp):
                raise UsageError(f"{oflag} {out} is inside the input folder {iflag} {inp}: write elsewhere")
        if kind == "file" and out.is_dir():
            raise UsageError(f"{oflag} {out} is an existing folder; it must name a file")
        if kind == "dir" and out.exists() and not out.is_dir():
            raise UsageError(f"{oflag} {out} is an existing file; it must name a folder")
    for i, (aflag, a, _) in enumerate(outputs):
        for bflag, b, _ in outputs[i + 1 :]:
            if _same(a, b):
                raise UsageError(f"{aflag} and {bflag} are the same path {a}: give each output its own")


__all__ = ["PATH_ROLES", "UsageError", "at_least", "check_paths", "non_negative_int", "positive_int"]

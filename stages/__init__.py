"""DVC stage entry points: `python -m stages.<name>`; each parses params + paths and calls the library.

Importing this package (which `python -m stages.<name>` does first) installs one handler for the
whole stage: an error on user input (a malformed or unknown key in params.yaml, a missing file, a
bad record: refineany3d.cli.USER_ERRORS, and YAML errors) ends in ONE line naming the stage and
the file, with exit status 2, and Ctrl-C in "interrupted" with exit 130, as on the `refineany3d`
command line (docs/bad_input.md). Any other exception is a bug and keeps its traceback (exit 1).
REFINEANY3D_DEBUG=1 shows the traceback of every error.
"""

from __future__ import annotations

import os
import sys


def _user_error(value: BaseException) -> bool:
    """The command line's own taxonomy of errors on user input, plus YAML errors (params files)."""
    import yaml

    from refineany3d.cli import USER_ERRORS

    return isinstance(value, USER_ERRORS + (yaml.YAMLError,))


def _stage_name() -> str:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    return spec.name if spec is not None and spec.name else "stages"


def params_path() -> str:
    """The stage's --params file (every stage reads its params from there; default params.yaml)."""
    argv = sys.argv
    return argv[argv.index("--params") + 1] if "--params" in argv[:-1] else "params.yaml"


def one_line(value: BaseException) -> str:
    """The error in one line: a YAML error as `FILE: not valid YAML: PROBLEM (line L, column C)`."""
    from refineany3d.cli import error_text

    mark = getattr(value, "problem_mark", None)
    if mark is not None:
        name = mark.name if not mark.name.startswith("<") else params_path()
        problem = getattr(value, "problem", None) or value
        return f"{name}: not valid YAML: {problem} (line {mark.line + 1}, column {mark.column + 1})"
    return " ".join(error_text(value).split())


def _excepthook(kind, value, tb) -> None:
    if os.environ.get("REFINEANY3D_DEBUG") or not (isinstance(value, KeyboardInterrupt) or _user_error(value)):
        sys.__excepthook__(kind, value, tb)
        return
    from refineany3d.errors import redact_url

    if isinstance(value, KeyboardInterrupt):
        print(f"{_stage_name()}: interrupted", file=sys.stderr)
        code = 130
    else:
        print(f"{_stage_name()}: error: {redact_url(one_line(value))}", file=sys.stderr)
        code = 2
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


sys.excepthook = _excepthook

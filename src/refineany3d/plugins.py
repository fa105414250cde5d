"""Plug-ins, detectron2-style: a table maps names to "package.module:function" targets that are
imported only when used, and an installed distribution joins by declaring entry points in one of
the groups below (pyproject.toml of the plug-in):

    [project.entry-points."refineany3d.backends"]
    my-judge = "my_pkg.backend:make_decider"        # refineany3d refine --model my-judge:ARG

    [project.entry-points."refineany3d.commands"]
    my-tool = "my_pkg.cli:add_my_tool"              # refineany3d my-tool ... (add_my_tool(sub) adds the parser)

Nothing here imports a plug-in's module before its name is asked for, and this module imports no
other module of the package (it is the floor the registries stand on).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib.metadata import entry_points

BACKEND_GROUP = "refineany3d.backends"
COMMAND_GROUP = "refineany3d.commands"


def resolve(target: str | Callable) -> Callable:
    """The callable a "module:function" target names (a callable is returned as it is)."""
    if callable(target):
        return target
    module, _, func = target.partition(":")
    if not module or not func:
        raise ValueError(f"a plug-in target is 'package.module:function', got {target!r}")
    return getattr(importlib.import_module(module), func)


def installed(group: str) -> dict[str, str]:
    """name -> "module:function" of every installed distribution's entry point in `group`."""
    return {ep.name: ep.value for ep in entry_points(group=group)}


__all__ = ["BACKEND_GROUP", "COMMAND_GROUP", "installed", "resolve"]

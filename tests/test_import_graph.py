"""The package reads top-down: no import circle between its modules, nor between its subpackages.

Every `import` / `from ... import` counts, at module level or inside a function (a lazy import is
still a dependency); a backend registered by name ("module:function", refine.backends.registry)
is a plug-in the registry imports on demand, not a static edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = "refineany3d"


def modules() -> dict[str, Path]:
    out = {}
    for f in (SRC / PKG).rglob("*.py"):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def known(name: str, mods: dict[str, Path]) -> str | None:
    """The longest module prefix of a dotted name ('refineany3d.io.omni3d.load' -> 'refineany3d.io.omni3d')."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def targets(mod: str, node: ast.ImportFrom, mods: dict[str, Path]) -> list[str]:
    here = mod.split(".") if mods[mod].name == "__init__.py" else mod.split(".")[:-1]
    if node.level:
        base = here[: len(here) - node.level + 1]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    return [f"{target}.{a.name}" if f"{target}.{a.name}" in mods else target for a in node.names]


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = (
                targets(m, node, mods)
                if isinstance(node, ast.ImportFrom)
                else [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else []
            )
            for t in (known(n, mods) for n in names):
                if t is not None and t != m:
                    edges[m].add(t)
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def package_of(mod: str) -> str:
    return ".".join(mod.split(".")[:2])


def test_the_graph_sees_lazy_and_relative_imports():
    g = import_graph()
    assert "refineany3d.refine.backends.registry" in g["refineany3d.refine.backends"]  # relative, module level
    assert "refineany3d.decision.codec" in g["refineany3d.refine.backends.gated"]  # lazy, inside a method
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle_between_modules():
    assert cycles(import_graph()) == []


def test_no_import_circle_between_subpackages():
    pkg: dict[str, set[str]] = {}
    for m, ts in import_graph().items():
        pkg.setdefault(package_of(m), set()).update(package_of(t) for t in ts if package_of(t) != package_of(m))
    assert cycles(pkg) == []

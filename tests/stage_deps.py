"""Which package modules each DVC stage runs, from its stage script's imports (a module-level or
lazy `import`, and the "module:function" plug-ins a backend registry loads on demand), closed
transitively; and whether the stage's `deps` in dvc.yaml cover them (a module file, or a folder
above it). tests/test_stage_deps.py asserts it; a stage whose deps miss a module would not rerun
when that module changes.

    python -m tests.stage_deps            # list what each stage's deps miss
    python -m tests.stage_deps --write    # add the missing entries to dvc.yaml (then `dvc commit` the
                                          # stages whose outputs those modules did not change)
"""

from __future__ import annotations

import argparse
import ast
import re
from functools import lru_cache
from pathlib import Path

import yaml

from tests.test_import_graph import SRC, import_graph, known, modules

REPO = SRC.parent
PLUGIN = re.compile(r"^(refineany3d(?:\.\w+)+):\w+$")


def plugin_edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the modules it names as "module:function" string constants (lazy plug-ins)."""
    out: dict[str, set[str]] = {}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and PLUGIN.match(node.value):
                t = known(node.value.split(":")[0], mods)
                if t is not None and t != m:
                    out.setdefault(m, set()).add(t)
    return out


def script_imports(script: Path, mods: dict[str, Path]) -> set[str]:
    """The package modules a stage script imports (absolute imports only, as stages use)."""
    names: list[str] = []
    for node in ast.walk(ast.parse(script.read_text(), str(script))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names += [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return {t for t in (known(n, mods) for n in names if n.startswith("refineany3d")) if t}


def closure(start: set[str], edges: dict[str, set[str]]) -> set[str]:
    seen, todo = set(), list(start)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += edges.get(m, ())
    return seen


def stage_script(cmd: str) -> Path | None:
    m = re.search(r"python -m (stages\.\w+)", cmd)
    return REPO / (m.group(1).replace(".", "/") + ".py") if m else None


def covered(path: str, deps: list[str]) -> bool:
    return any(path == d or path.startswith(d.rstrip("/") + "/") for d in deps)


@lru_cache(maxsize=1)
def all_edges() -> dict[str, set[str]]:
    """The import graph with the plug-in edges added (parsed once per process)."""
    edges = import_graph()
    for m, ts in plugin_edges(modules()).items():
        edges.setdefault(m, set()).update(ts)
    return edges


def required_files(script: Path) -> set[str]:
    """Repo-relative files of every package module the stage script reaches."""
    mods = modules()
    return {str(mods[m].relative_to(REPO)) for m in closure(script_imports(script, mods), all_edges())}


def missing_deps(dvc_yaml: Path = REPO / "dvc.yaml") -> dict[str, list[str]]:
    """stage -> the module files its deps do not cover (stages that run a stages/ script only)."""
    out = {}
    for name, st in yaml.safe_load(dvc_yaml.read_text())["stages"].items():
        script = stage_script(st["cmd"] if isinstance(st["cmd"], str) else " ".join(st["cmd"]))
        if script is None:
            continue
        deps = [d if isinstance(d, str) else next(iter(d)) for d in st.get("deps", [])]
        miss = sorted(f for f in required_files(script) if not covered(f, deps))
        if miss:
            out[name] = miss
    return out


def compress(files: list[str]) -> list[str]:
    """Whole folders where every .py file below one is needed, else the files."""
    need = set(files)
    out: set[str] = set()
    for f in files:
        folder, best = Path(f).parent, None
        while folder != REPO.relative_to(REPO) and str(folder).startswith("src/refineany3d/"):
            below = {str(p.relative_to(REPO)) for p in (REPO / folder).rglob("*.py")}
            if below <= need:
                best = folder
            folder = folder.parent
        out.add(str(best) if best else f)
    return sorted(d for d in out if not any(d != o and d.startswith(o + "/") for o in out))


def write_missing(dvc_yaml: Path = REPO / "dvc.yaml") -> dict[str, list[str]]:
    """Insert each stage's missing entries after its last code dep (stages/, src/); returns them."""
    lines = dvc_yaml.read_text().splitlines(keepends=True)
    added = {}
    for name, files in missing_deps(dvc_yaml).items():
        start = lines.index(f"  {name}:\n")
        i = start + 1
        while not lines[i].startswith("    deps:"):
            i += 1
        last = i
        j = i + 1
        while j < len(lines) and lines[j].startswith("      - "):
            if lines[j].startswith(("      - src/", "      - stages/")):
                last = j
            j += 1
        new = compress(files)
        lines[last + 1 : last + 1] = [f"      - {d}\n" for d in new]
        added[name] = new
    dvc_yaml.write_text("".join(lines))
    return added


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help="add the missing entries to dvc.yaml")
    args = ap.parse_args()
    result = write_missing() if args.write else missing_deps()
    for name, files in result.items():
        print(f"{name}: {'added' if args.write else 'misses'} {' '.join(files)}")
    print(f"{len(result)} stages {'updated' if args.write else 'with missing deps'}")


if __name__ == "__main__":
    main()

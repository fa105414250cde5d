"""Each DVC stage's deps cover the package modules its stage script runs (tests/stage_deps.py),
so that a change to any of them reruns the stage. `python -m tests.stage_deps --write` adds what
is missing."""

from __future__ import annotations

from tests.stage_deps import REPO, compress, missing_deps, plugin_edges, required_files
from tests.test_import_graph import modules


def test_every_stage_lists_the_modules_it_imports():
    missing = missing_deps()
    assert missing == {}, "dvc.yaml deps miss modules (run `python -m tests.stage_deps --write`): " + "; ".join(
        f"{k}: {' '.join(v)}" for k, v in missing.items()
    )


def test_a_stage_missing_a_module_is_found(tmp_path):
    dvc = tmp_path / "dvc.yaml"
    dvc.write_text(
        "stages:\n  filter:\n    cmd: python -m stages.filter --out x\n    deps:\n      - stages/filter.py\n"
        "      - src/refineany3d/curation\n"
    )
    miss = missing_deps(dvc)["filter"]
    assert "src/refineany3d/config.py" in miss and "src/refineany3d/io/omni3d.py" in miss
    assert not any(m.startswith("src/refineany3d/curation/") for m in miss)  # the folder covers its files


def test_registry_plug_ins_count_as_imports():
    edges = plugin_edges(modules())
    assert "refineany3d.refine.gainhead" in edges["refineany3d.refine.backends"]  # "module:function" string
    assert "src/refineany3d/refine/gainhead.py" in required_files(REPO / "stages/refine.py")


def test_compress_takes_a_folder_only_when_all_of_it_is_needed():
    geo = sorted(str(p.relative_to(REPO)) for p in (REPO / "src/refineany3d/geometry").rglob("*.py"))
    assert compress(geo) == ["src/refineany3d/geometry"]
    assert compress(geo[:1]) == geo[:1]

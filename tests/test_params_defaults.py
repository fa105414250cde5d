"""One source of truth for params (issue 16): params.yaml is the dataclass defaults of
refineany3d.config, apart from the overrides declared here, each with its reason. A new key, a
changed default or a value edited in only one of the two places fails this test."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from refineany3d.config import Params

REPO = Path(__file__).resolve().parents[1]

# key (dotted; a prefix covers everything below it) -> why params.yaml differs from the dataclass default
OVERRIDES = {
    "kitti.roots": "the project's real frames beside the checkout; the library default is no root",
    "kitti.results": "Point-GNN results beside the checkout; the library default is none",
    "kitti.partitions": "the fixed train / test parts of kitti_tiny101; the library default is none",
    "refine3d.splits": "the embedded dataset's split files; the library default is none",
    "refine3d.backends": "adds the tiny VLM, which exists only after the VLM stages ran, and the plan head",
    "refine3d.cot_backends": "the tiny VLM's CoT twin, which exists only after its stages ran",
    "refine3d.optional": "the tiny VLM is optional (skipped when absent)",
    "refine3d.backend_max_objects": "the tiny VLM is slow on CPU: a seeded subset",
    "gain_head.plans": "the full run also trains the plan head (the val choice); the library default: steps only",
    "visual_head.plans": "the full run also trains the visual plan head; the library default: steps only",
    "experiments.backends": "adds the plan heads' rows (only gain_head.plans makes them), first as the best val AP3D",
    "experiments.convergence_backends": "adds the plan head (only gain_head.plans makes it), the gain head, the fusion",
    "refine.model": "the plan head, the best val AP3D; the library default: the steps-only head every profile trains",
    "refine.kitti_backends": "adds the plan head (refine.model), which only gain_head.plans makes",
    "perturb.workers": "2 processes on the 2-core default machine; the library default is 1",
    "vlm.cpu_threads": "2 torch threads (the machine's 2 cores), explicitly; the library default 0 = torch's choice",
}
DEFAULTED = {
    "vlm.crop_root": "not in params.yaml: the stages pass the crops folder explicitly",
}


def flatten(node, prefix: str = "") -> dict[str, object]:
    """Dotted leaf keys; a mapping with non-identifier keys (paths, backend specs) is one leaf."""
    if isinstance(node, dict) and node and all(isinstance(k, str) and k.isidentifier() for k in node):
        out = {}
        for k, v in node.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): node}


def covered(key: str, table: dict) -> bool:
    return any(key == k or key.startswith(k + ".") for k in table)


def test_params_yaml_is_the_dataclass_defaults_but_the_declared_overrides():
    yaml_leaves = flatten(yaml.safe_load((REPO / "params.yaml").read_text()))
    default_leaves = flatten(dataclasses.asdict(Params()))
    differ = sorted(
        k
        for k in set(yaml_leaves) | set(default_leaves)
        if yaml_leaves.get(k, "<absent>") != default_leaves.get(k, "<absent>")
    )
    undeclared = [k for k in differ if not covered(k, OVERRIDES) and not covered(k, DEFAULTED)]
    assert not undeclared, (
        f"params.yaml and the dataclass defaults differ at {undeclared}: change one to match "
        "the other, or declare the override (with its reason) in tests/test_params_defaults.py"
    )
    stale = [k for k in OVERRIDES if not any(covered(d, {k: 0}) for d in differ)]
    assert not stale, f"declared overrides that no longer differ (remove them): {stale}"
    missing = [k for k in DEFAULTED if k in yaml_leaves]
    assert not missing, f"{missing} are in params.yaml now: remove them from DEFAULTED"

"""Fixture perturbation samples built by the real pipeline (filter -> perturb) from the real KITTI
frames in ../shared/data/real: the same samples.parquet columns and crops the decision model
trains on, about 20 objects x 9 slots. The filter is loosened (any truncation / visibility) so
that the tiny set keeps every annotated object."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pytest

from refineany3d.config import FilterConfig, PerturbConfig
from refineany3d.curation.filter import filter_files, write_parquet
from refineany3d.curation.perturb import run_perturb
from refineany3d.io import kitti_root_to_omni3d, save_omni3d

LOOSE_FILTER = FilterConfig(
    min_footprint_px=16.0, max_truncation=1.0, min_visibility=0.0, min_iou_tight_proj=0.0, max_geom_truncation=1.0
)


def build_kitti_samples(roots: dict[str, Path], out: Path) -> dict:
    kept = []
    datasets = {}
    for name, root in roots.items():
        path = save_omni3d(kitti_root_to_omni3d(root, name=name), out / f"{name}.json")
        datasets[name] = (path, root)
        kept.append(filter_files([path], root, LOOSE_FILTER).kept)
    write_parquet(pa.concat_tables(kept), out / "annotations.parquet")
    m = run_perturb(
        out / "annotations.parquet",
        out / "crops",
        out / "samples.parquet",
        out / "rejects.parquet",
        out / "perturb.json",
        None,
        PerturbConfig(shard_size=8),
        progress=False,
    )
    return {"samples": out / "samples.parquet", "crops": out / "crops", "datasets": datasets, "n": m["n_samples"]}


@pytest.fixture(scope="session")
def kitti_samples(tmp_path_factory, kitti_roots) -> dict:
    return build_kitti_samples(kitti_roots, tmp_path_factory.mktemp("kitti_samples"))


TINY = dict(
    input_size=64,
    width=[8, 12, 16],
    hidden=32,
    epochs=2,
    batch_size=32,
    splits=["train"],
    val_fraction=0.3,
    workers=0,
    threads=2,
)


@pytest.fixture(scope="session")
def trained_model(kitti_samples, tmp_path_factory) -> dict:
    """A tiny decision model trained for 2 epochs on the KITTI fixture samples (its run folder)."""
    from refineany3d.config import DecisionConfig
    from refineany3d.decision.train import train_decision

    out = tmp_path_factory.mktemp("decision")
    run = train_decision(DecisionConfig(**TINY), kitti_samples["samples"], out, kitti_samples["crops"], progress=False)
    return {"dir": out, "run": run, **kitti_samples}

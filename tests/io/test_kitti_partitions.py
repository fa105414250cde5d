"""Fixed, id-based parts of a KITTI root (params kitti.partitions; stage convert_kitti)."""

from __future__ import annotations

from pathlib import Path

import pytest

from refineany3d.config import KittiConfig
from refineany3d.errors import DataError
from refineany3d.io import kitti_root_to_omni3d
from refineany3d.io.convert import frame_subset

from ..conftest import REAL as REAL_ROOT

REAL = REAL_ROOT / "kitti_tiny101"


@pytest.mark.skipif(not REAL.is_dir(), reason=f"the real KITTI frames are not here ({REAL})")
def test_the_parts_split_the_frames_by_id_and_keep_their_annotations():
    ds = kitti_root_to_omni3d(REAL, "training", "p2", name="kitti_tiny101")
    train, test = frame_subset(ds, "000000", "000034", "train"), frame_subset(ds, "000035", "000049", "test")
    stems = lambda d: {Path(im["file_path"]).stem for im in d.images}  # noqa: E731
    assert len(train.images) == 35 and len(test.images) == 15 and not stems(train) & stems(test)
    assert len(train.annotations) + len(test.annotations) == len(ds.annotations)  # nothing lost, nothing twice
    assert test.info["partition"] == "test" and test.info["name"] == "kitti_tiny101"
    with pytest.raises(DataError, match="no frame id"):
        frame_subset(ds, "900000", "900010", "none")


def test_partitions_are_validated():
    roots = {"a": "x"}
    KittiConfig(roots=roots, partitions={"a": {"train": ["000000", "000034"], "test": ["000035", "000049"]}})
    with pytest.raises(ValueError, match="overlap"):
        KittiConfig(roots=roots, partitions={"a": {"train": ["000000", "000035"], "test": ["000035", "000049"]}})
    with pytest.raises(ValueError, match="not in kitti.roots"):
        KittiConfig(roots=roots, partitions={"b": {"test": ["000000", "000001"]}})
    with pytest.raises(ValueError, match="first <= last"):
        KittiConfig(roots=roots, partitions={"a": {"test": ["000009", "000001"]}})

"""The CNN stand-in's module, preprocessing, head decoding and checkpoints."""

import numpy as np
import pytest
import torch

from refineany3d.actions import ALL_ACTIONS, Direction
from refineany3d.decision.model import (
    Arch,
    DecisionCNN,
    action_targets,
    count_macs,
    decode,
    load_model,
    preprocess,
    save_checkpoint,
)
from refineany3d.errors import DataError


def test_preprocess_downscales_to_unit_range_nchw():
    img = np.full((336, 336, 3), 255, np.uint8)
    img[:, :168] = 0
    x = preprocess([img, img], 112)
    assert x.shape == (2, 3, 112, 112) and x.dtype == np.float32
    assert x.min() == 0.0 and x.max() == 1.0 and x[0, 0, 0, :56].max() == 0.0


def test_decode_reads_magnitude_only_when_not_ok():
    d, m = action_targets(ALL_ACTIONS)
    assert list(d) == [0, 0, 0, 2, 2, 2, 1] and list(m) == [0, 1, 2, 0, 1, 2, -1]
    dl, ml = np.eye(3)[d], np.eye(3)[np.maximum(m, 0)]
    assert decode(dl, ml) == list(ALL_ACTIONS)
    ok_any_mag = decode(np.array([[0, 5.0, 0]] * 3), np.eye(3))
    assert all(a.direction is Direction.OK and a.tokens == "<depth_ok>" for a in ok_any_mag)


def test_forward_shapes_and_checkpoint_round_trip(tmp_path):
    arch = Arch(64, (8, 8, 16), 32)
    model = DecisionCNN(arch).eval()
    x = torch.rand(3, 3, 64, 64)
    with torch.no_grad():
        d, m = model(x)
    assert d.shape == (3, 3) and m.shape == (3, 3)
    save_checkpoint(model, tmp_path / "decision.pt", {"note": "test"})
    loaded, ckpt = load_model(tmp_path)  # a run folder resolves to decision.pt
    with torch.no_grad():
        d2, m2 = loaded(x)
    assert torch.equal(d, d2) and torch.equal(m, m2) and ckpt["note"] == "test" and loaded.arch == arch
    assert count_macs(arch) > 0


def test_load_model_errors_name_the_file(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_model(tmp_path / "nope.pt")
    torch.save({"format": "other"}, tmp_path / "x.pt")
    with pytest.raises(DataError, match="x.pt.*not a decision model"):
        load_model(tmp_path / "x.pt")

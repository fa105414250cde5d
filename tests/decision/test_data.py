"""Training samples: read from the perturb stage's table, rendered with the shared render function."""

from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from refineany3d.config import DecisionAugmentConfig
from refineany3d.curation.perturb import render_row as perturb_render_row
from refineany3d.decision.data import RenderedSamples, jitter_crop, read_samples, render_row, split_by_annotation
from refineany3d.errors import DataError
from refineany3d.render import CropTransform


def test_read_samples_keeps_every_row_and_valid_targets(kitti_samples):
    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    assert len(t) == kitti_samples["n"] > 100
    assert set(np.unique(t.slot)) == set(range(9))
    assert np.all((t.direction == 0) == (t.magnitude == -1))
    assert len(read_samples(kitti_samples["samples"], kitti_samples["crops"], splits=["val"])) == 0  # all "train"


def test_unaugmented_render_is_the_perturb_stage_render(kitti_samples):
    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    rows = pq.read_table(kitti_samples["samples"]).to_pylist()
    for i in (0, 5, 40):
        np.testing.assert_array_equal(render_row(t, i, None, None), perturb_render_row(rows[i], kitti_samples["crops"]))


def test_split_holds_out_whole_annotations_deterministically():
    ann = np.repeat(np.arange(50), 9)
    tr, va = split_by_annotation(ann, 0.2, seed=3)
    assert len(tr) + len(va) == len(ann) and not set(ann[tr]) & set(ann[va])
    assert 3 <= len(set(ann[va])) <= 20
    tr2, va2 = split_by_annotation(ann, 0.2, seed=3)
    assert np.array_equal(va, va2) and not np.array_equal(va, split_by_annotation(ann, 0.2, seed=4)[1])


def test_crop_jitter_keeps_the_crop_transform_consistent():
    rng = np.random.default_rng(0)
    crop = np.zeros((336, 336, 3), np.uint8)
    crop[100:110, 200:210] = 255  # a bright square at crop px (200..209, 100..109)
    t = CropTransform(50.0, 20.0, 1.3, 336)
    warped, t2 = jitter_crop(crop, t, rng, 0.1)
    uv_image = np.array([50.0 + 204.5 / 1.3, 20.0 + 104.5 / 1.3])  # image px of the square's centre
    u, v = t2.to_crop(uv_image)
    ys, xs = np.nonzero(warped[..., 0] > 128)
    assert abs(xs.mean() - u) < 1.0 and abs(ys.mean() - v) < 1.0


def test_dataset_items_and_augmentation_reproducibility(kitti_samples):
    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    ds = RenderedSamples(t, 64, DecisionAugmentConfig(), seed=1)
    x, c, d, m, r = ds[3]
    assert x.shape == (3, 64, 64) and d == t.direction[3] + 1 and m == t.magnitude[3]
    assert c.shape == (0,)  # an image-only model gets no context
    from refineany3d.actions import SLOTS, target_action

    assert target_action(float(r)) == SLOTS[t.slot[3]].action  # the re-drawn r stays in the slot
    assert np.array_equal(ds[3][0].numpy(), x.numpy())
    ds.set_epoch(1)
    assert not np.array_equal(ds[3][0].numpy(), x.numpy())


def test_context_follows_the_redrawn_box_and_the_mirror(kitti_samples):
    from refineany3d.decision.context import CONTEXT_FEATURES, context_vector

    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    plain = RenderedSamples(t, 64, DecisionAugmentConfig(), seed=1)
    ds = RenderedSamples(t, 64, DecisionAugmentConfig(), seed=1, context=True)
    mirrored = {}
    for i in range(12):
        x, c, *_, r = ds[i]
        assert np.array_equal(x.numpy(), plain[i][0].numpy())  # the context draws no random numbers
        assert c.shape == (len(CONTEXT_FEATURES),)
        gt = t.gt_box(i)
        box = gt.shifted_depth(float(r) * gt.s_obj)
        want = context_vector(t.K[i].reshape(3, 3), t.transform(i), box)
        np.testing.assert_allclose(c[5], want[5], rtol=1e-4)  # log(d / s_obj) of the redrawn box
        np.testing.assert_allclose(c[1:], want[1:], rtol=1e-4)
        mirrored[i] = bool(np.isclose(c[0], -want[0], rtol=1e-5) and not np.isclose(want[0], 0))
        assert mirrored[i] or np.isclose(c[0], want[0], rtol=1e-5)
    assert any(mirrored.values()) and not all(mirrored.values())  # hflip p = 0.5 flips the ray's x


def test_bad_tables_are_errors_naming_the_file(tmp_path, kitti_samples):
    with pytest.raises(DataError, match="not found"):
        read_samples(tmp_path / "none.parquet")
    table = pq.read_table(kitti_samples["samples"])
    pq.write_table(table.drop(["K"]), tmp_path / "nok.parquet")
    with pytest.raises(DataError, match=r"nok.parquet.*lacks columns \['K'\]"):
        read_samples(tmp_path / "nok.parquet")
    import pyarrow as pa

    bad = table.set_column(
        table.column_names.index("target_magnitude"), "target_magnitude", pa.array([5] * table.num_rows, pa.int32())
    )
    pq.write_table(bad, tmp_path / "bad.parquet")
    with pytest.raises(DataError, match="invalid target"):
        read_samples(tmp_path / "bad.parquet")
    t = read_samples(kitti_samples["samples"], tmp_path)  # crops folder without the crops
    with pytest.raises(DataError, match="cannot read"):
        render_row(t, 0, None, None)


def test_redrawn_perturbation_keeps_slot_target_and_ray(kitti_samples):
    from refineany3d.actions import SLOTS, target_action
    from refineany3d.decision.data import redraw_box

    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    rng = np.random.default_rng(0)
    for i in range(0, len(t), 7):
        gt, box = t.gt_box(i), redraw_box(t, i, rng)
        r = (box.depth - gt.depth) / gt.s_obj
        assert target_action(r) == SLOTS[t.slot[i]].action
        np.testing.assert_allclose(box.center / box.depth, gt.center / gt.depth, atol=1e-12)
        np.testing.assert_allclose(t.box(i).depth - gt.depth, t.r[i] * gt.s_obj, atol=1e-9)


def test_concat_tables_keeps_each_sources_crops_and_ids_apart(kitti_samples, monkeypatch):
    from refineany3d.decision.data import concat_tables

    a = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    monkeypatch.chdir(kitti_samples["crops"].parent)  # the extra table's crops root given relative, as in dvc.yaml
    b = read_samples(kitti_samples["samples"], Path(kitti_samples["crops"].name))
    c = concat_tables(a, b)
    assert len(c) == len(a) + len(b) and c.root == a.root
    assert set(c.ann_id[: len(a)]).isdisjoint(c.ann_id[len(a) :])  # no object on both sides of a split
    assert all(Path(p).is_absolute() and Path(p).is_file() for p in c.crop_path[len(a) :])
    assert all(c.crop_file(i).is_file() for i in range(len(c)))
    np.testing.assert_array_equal(c.center[len(a) :], b.center)


def test_sim_to_real_degradations_change_the_crop_not_the_wireframe_geometry(kitti_samples):
    from refineany3d.decision.data import add_noise, jpeg_roundtrip

    t = read_samples(kitti_samples["samples"], kitti_samples["crops"])
    crop = cv2.imread(str(t.crop_file(0)))
    rng = np.random.default_rng(0)
    noisy, jpg = add_noise(crop, rng, 0.05), jpeg_roundtrip(crop, rng)
    assert noisy.shape == jpg.shape == crop.shape and noisy.dtype == jpg.dtype == np.uint8
    assert 0 < np.abs(noisy.astype(int) - crop).mean() < 0.05 * 255 and np.abs(jpg.astype(int) - crop).mean() > 0
    off = DecisionAugmentConfig()  # defaults off: the default's augmentation stream is unchanged
    on = DecisionAugmentConfig(noise_sd=0.05, jpeg_prob=1.0)
    a, b, c = (render_row(t, 0, aug, np.random.default_rng(1)) for aug in (off, off, on))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 0

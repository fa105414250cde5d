"""The generated tiny dataset: Omni3D layout and fields, ids, splits, novel categories and
cameras, depth maps, determinism, and the non-interpenetration of objects."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from refineany3d.categories import NAME_TO_ID
from refineany3d.geometry import box3d_iou, cuboid_corners
from refineany3d.synth import NAMES, decode_depth, generate, novel_names, resolve_preset
from refineany3d.synth.catalog import REGIMES
from refineany3d.synth.layout import sample_scene
from refineany3d.synth.render import render
from refineany3d.synth.writer import scene_seed

OMNI3D_ANN_FIELDS = {
    "id": int,
    "image_id": int,
    "category_id": int,
    "category_name": str,
    "dataset_id": int,
    "valid3D": bool,
    "bbox2D_tight": list,
    "bbox2D_proj": list,
    "bbox2D_trunc": list,
    "bbox3D_cam": list,
    "center_cam": list,
    "dimensions": list,
    "R_cam": list,
    "behind_camera": bool,
    "visibility": float,
    "truncation": float,
    "segmentation_pts": int,
    "lidar_pts": int,
    "depth_error": float,
}
SPLITS = ["train", "val", "test", "test_novel", "test_cam0.5", "test_cam0.75", "test_cam1.5"]


def test_every_split_of_every_regime_is_written_and_loads_with_the_omni3d_reader(tiny_root, tiny_datasets):
    expected = {f"{NAMES[r]}_{s}" for r in REGIMES for s in SPLITS}
    assert set(tiny_datasets) == expected
    for name, ds in tiny_datasets.items():
        assert ds.info["name"] + "_" + ds.info["split"] == name
        assert set(ds.info) >= {"id", "source", "name", "split", "version", "url"}
        assert all(im["dataset_id"] == ds.info["id"] for im in ds.images)
        assert all(a["dataset_id"] == ds.info["id"] for a in ds.annotations)
    assert (tiny_root / "synth_stats.json").is_file()


def test_annotations_carry_every_omni3d_field_with_consistent_values(tiny_datasets):
    n = 0
    for ds in tiny_datasets.values():
        names = {c["name"] for c in ds.categories}
        for a in ds.annotations:
            n += 1
            for key, typ in OMNI3D_ANN_FIELDS.items():
                assert isinstance(a[key], typ), (key, a[key])
            assert a["category_id"] == NAME_TO_ID[a["category_name"]] and a["category_name"] in names
            assert 0.0 <= a["visibility"] <= 1.0 and 0.0 <= a["truncation"] <= 1.0
            assert a["lidar_pts"] == a["segmentation_pts"] >= 0 and a["depth_error"] == -1.0
            assert (a["bbox2D_tight"][0] < 0) == (a["lidar_pts"] == 0)
            assert a["valid3D"] and not a["behind_camera"] and a["center_cam"][2] > 0
            np.testing.assert_allclose(
                a["bbox3D_cam"],
                cuboid_corners(np.array(a["center_cam"]), np.array(a["dimensions"]), np.array(a["R_cam"]))[0],
                atol=1e-5,
            )
    assert n > 100


def test_tight_box_lies_inside_the_projected_box_for_unoccluded_objects(tiny_datasets):
    checked = 0
    for ds in tiny_datasets.values():
        for a in ds.annotations:
            if a["visibility"] == 1.0 and a["lidar_pts"] > 0:
                t, p = np.array(a["bbox2D_tight"]), np.array(a["bbox2D_proj"])
                assert t[0] >= p[0] - 1e-3 and t[1] >= p[1] - 1e-3 and t[2] <= p[2] + 1e-3 and t[3] <= p[3] + 1e-3
                checked += 1
    assert checked > 50


def test_ids_are_unique_across_files(tiny_datasets):
    image_ids, ann_ids = [], []
    for name, ds in tiny_datasets.items():
        if name.endswith("_test_novel"):  # derived from *_test: the same images and annotations
            test = tiny_datasets[name.replace("_test_novel", "_test")]
            assert {im["id"] for im in ds.images} <= {im["id"] for im in test.images}
            assert {a["id"] for a in ds.annotations} <= {a["id"] for a in test.annotations}
            continue
        image_ids += [im["id"] for im in ds.images]
        ann_ids += [a["id"] for a in ds.annotations]
    assert len(image_ids) == len(set(image_ids)) and len(ann_ids) == len(set(ann_ids))


def test_novel_categories_never_appear_in_train_and_only_novel_ones_in_test_novel(tiny_datasets):
    for regime in REGIMES:
        novel = set(novel_names(regime))
        train = tiny_datasets[f"{NAMES[regime]}_train"]
        assert novel.isdisjoint(a["category_name"] for a in train.annotations)
        assert novel.isdisjoint(c["name"] for c in train.categories)
        tn = tiny_datasets[f"{NAMES[regime]}_test_novel"]
        assert {c["name"] for c in tn.categories} == novel
        assert all(a["category_name"] in novel for a in tn.annotations)
        test_novel = [a for a in tiny_datasets[f"{NAMES[regime]}_test"].annotations if a["category_name"] in novel]
        assert len(tn.annotations) == len(test_novel)


@pytest.mark.parametrize("scale", [0.5, 0.75, 1.5])
def test_novel_camera_files_rescale_the_intrinsics_of_the_same_test_scenes(tiny_datasets, scale):
    for regime in REGIMES:
        test = tiny_datasets[f"{NAMES[regime]}_test"]
        cam = tiny_datasets[f"{NAMES[regime]}_test_cam{scale:g}"]
        assert cam.images
        by_scene = {im["scene_index"]: im for im in test.images}
        test_anns, cam_anns = test.annotations_by_image(), cam.annotations_by_image()
        for im in cam.images:
            ref = by_scene[im["scene_index"]]
            np.testing.assert_allclose(im["K"], np.diag([scale, scale, 1.0]) @ np.array(ref["K"]))
            assert (im["width"], im["height"]) == (round(scale * ref["width"]), round(scale * ref["height"]))
            a, b = test_anns[ref["id"]], cam_anns[im["id"]]
            assert [x["center_cam"] for x in a] == [x["center_cam"] for x in b]  # same 3D boxes
            assert [x["category_name"] for x in a] == [x["category_name"] for x in b]


def test_depth_maps_are_16_bit_metric_and_agree_with_the_boxes(tiny_root, tiny_datasets):
    ds = tiny_datasets["SynthStreet_val"]
    for im in ds.images[:3]:
        depth = decode_depth(tiny_root / im["depth_path"])
        assert depth.shape == (im["height"], im["width"]) and depth.dtype == np.float32
        assert depth.max() > 1.0 and (depth == 0).any()  # metres; sky has no depth
        for a in ds.annotations_by_image()[im["id"]]:
            if a["lidar_pts"] == 0:
                continue
            x1, y1, x2, y2 = (int(v) for v in a["bbox2D_tight"])
            d = depth[y1 : y2 + 1, x1 : x2 + 1]
            z = np.array(a["bbox3D_cam"])[:, 2]
            assert ((d >= z.min() - 0.01) & (d <= z.max() + 0.01)).any()  # some surface of the box in its box


def test_depth_png_is_the_z_buffer_and_visible_pixels_lie_on_their_objects(tiny_root, tiny_datasets):
    """Re-render a stored scene from its seed: the decoded depth PNG is the z-buffer (to the 1/256 m
    step), and every visible pixel of an object back-projects into that object's 3D box."""
    ds = tiny_datasets["SynthRoom_val"]
    im = ds.images[0]
    scene = sample_scene("room", scene_seed(3, "room", "val", im["scene_index"]), 160, 120, allow_novel=True)
    np.testing.assert_allclose(scene.camera.K, im["K"])
    frame = render(scene)
    stored = decode_depth(tiny_root / im["depth_path"])
    assert np.abs(stored - frame.depth).max() <= 0.5 / 256 + 1e-6
    owner = np.where(frame.tid >= 0, frame.tri_obj[frame.tid], -1)  # (H, W) object index per pixel
    anns = ds.annotations_by_image()[im["id"]]
    for k, (_obj, ann) in enumerate(zip(scene.objects, anns)):
        i, j = np.nonzero(owner == k)
        assert len(i) == ann["lidar_pts"]
        pts = scene.camera.backproject(np.stack([j, i], 1).astype(float), stored[i, j])  # (n, 3)
        local = (pts - np.array(ann["center_cam"])) @ np.array(ann["R_cam"])
        assert np.all(np.abs(local) <= np.array(ann["dimensions"])[[2, 1, 0]] / 2 + 0.005)


def test_objects_never_interpenetrate(tiny_datasets):
    pairs = 0
    for name, ds in tiny_datasets.items():
        if "cam" in name or "novel" in name:
            continue
        for anns in ds.annotations_by_image().values():
            if len(anns) < 2:
                continue
            c = np.array([a["bbox3D_cam"] for a in anns])
            iou = box3d_iou(c, c)
            off = iou[~np.eye(len(anns), dtype=bool)]
            assert off.max() < 1e-6, name
            pairs += off.size
    assert pairs > 20


def file_digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_same_seed_gives_byte_identical_files_with_any_worker_count(tiny_root, tmp_path):
    again = tmp_path / "again"
    generate(again, resolve_preset("tiny"), seed=3, workers=1, progress=False)
    assert file_digests(again) == file_digests(tiny_root)
    other = tmp_path / "other"
    generate(other, resolve_preset("tiny", images=3), seed=4, workers=1, regimes=("tabletop",), progress=False)
    a = json.loads((other / "Omni3D" / "SynthTabletop_train.json").read_text())
    b = json.loads((tiny_root / "Omni3D" / "SynthTabletop_train.json").read_text())
    assert a["annotations"][0]["center_cam"] != b["annotations"][0]["center_cam"]  # another seed, other scenes

"""Constructed scenes: the annotations are what the render shows (depth map = surface depth,
visibility falls under occlusion, tight box inside the projected box, truncation, corners)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from refineany3d.geometry import Box3D, Camera, cuboid_corners, rotation_y
from refineany3d.synth.annotate import annotate
from refineany3d.synth.catalog import BY_NAME, CATALOG, Composite, build_composite
from refineany3d.synth.materials import RECEIVES_SHADOW, Materials
from refineany3d.synth.mesh import MeshBuilder
from refineany3d.synth.render import render
from refineany3d.synth.scene import Light, Look, PlacedObject, Scene, footprint_of
from refineany3d.synth.writer import encode_depth

K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
CAM_H = 1.5


def cuboid(l, h, w, mats) -> Composite:
    b = MeshBuilder()
    b.box((-l / 2, 0, -w / 2), (l / 2, h, w / 2), mats.add((0.6, 0.3, 0.2)))
    mesh = b.build()
    mesh.verts[:, :, 1] += h / 2  # centre it (local y spans -h/2 .. h/2)
    return Composite(BY_NAME["box"], mesh, np.array([w, h, l]))


def make_scene(items, width=320, height=240) -> Scene:
    """items: (composite, center_cam, yaw); a level camera 1.5 m above a ground plane."""
    mats = Materials()
    b = MeshBuilder()
    ground = mats.add((0.3, 0.3, 0.3), flags=RECEIVES_SHADOW)
    b.quad([(-30, 0, 0.5), (30, 0, 0.5), (30, 0, 80), (-30, 0, 80)], ground)
    cam_w = np.array([0.0, -CAM_H, 0.0])
    light = Light(np.full(3, 0.4), np.array([0.3, -0.8, -0.5]), np.ones(3), np.zeros(3), np.zeros(3), 1.0)
    look = Look(np.ones(3), 0.5, 0.1, 1.0, (0, 0), np.array([0.7, 0.75, 0.8, 0.3, 0.4, 0.8, 0.0, 0.0]))
    scene = Scene(
        "street",
        Camera(K * [[width / 320], [height / 240], [1]], width, height),
        np.eye(3),
        cam_w,
        b.build(to_local=False),
        mats,
        light,
        look,
    )
    for comp, centre, yaw in items:
        R = rotation_y(yaw)
        t_w = np.asarray(centre, dtype=np.float64) + cam_w
        obj = PlacedObject(comp, R, t_w, yaw, footprint_of(comp.dims, R, t_w, yaw))
        obj.box = Box3D(centre, comp.dims, R)
        scene.objects.append(obj)
    return scene


def ray_box_entry(box: Box3D, cam: Camera, uv: np.ndarray) -> np.ndarray:
    """z of the first intersection of the pixel rays (N, 2) with the box (slab method, local frame)."""
    d = cam.backproject(uv, 1.0) @ box.R  # (N, 3) ray directions in the box frame (z = 1 in camera)
    o = -box.center @ box.R  # camera centre in the box frame
    half = box.dims[[2, 1, 0]] / 2
    with np.errstate(divide="ignore"):
        t1, t2 = (-half - o) / d, (half - o) / d
    return np.maximum(np.minimum(t1, t2), -np.inf).max(axis=1)  # entry parameter = camera z


def merge(scene: Scene, extra: Materials) -> Materials:
    """Scene materials followed by extra's (object material ids were made in extra: shift them)."""
    base = scene.materials.array()
    out = Materials()
    for row in np.concatenate([extra.array(), base]):
        out.add(row[:3], int(row[3]), float(row[4]), float(row[5]), int(row[6]))
    scene.env.mats[:] += len(extra)
    return out


def decode_depth_bytes(data: bytes) -> np.ndarray:
    q = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    return q.astype(np.float32) / 256.0


def scene_with(items_fn):
    mats = Materials()
    scene = make_scene(items_fn(mats))
    scene.materials = merge(scene, mats)
    return scene


def test_depth_map_equals_the_box_surface_depth_at_visible_pixels():
    scene = scene_with(lambda m: [(cuboid(2.0, 1.2, 1.0, m), [0.4, CAM_H - 0.6, 8.0], 0.6)])
    frame = render(scene)
    box = scene.objects[0].box
    i, j = np.nonzero(frame.tri_obj[frame.tid] == 0)
    assert len(i) > 500
    z_true = ray_box_entry(box, scene.camera, np.stack([j, i], 1).astype(float))
    np.testing.assert_allclose(frame.depth[i, j], z_true, rtol=1e-5)
    stored = decode_depth_bytes(encode_depth(frame.depth))
    assert np.abs(stored[i, j] - z_true).max() <= 0.5 / 256 + 1e-6  # the 1/256 m PNG quantisation


def test_visibility_falls_when_an_object_is_occluded():
    back = lambda m: [(cuboid(2.0, 1.5, 1.5, m), [0.0, CAM_H - 0.75, 12.0], 0.3)]
    alone = annotate(s := scene_with(back), s.camera, render(s))[0]
    assert alone["visibility"] == 1.0 and alone["truncation"] == 0.0
    both = lambda m: back(m) + [(cuboid(1.0, 1.0, 0.8, m), [0.3, CAM_H - 0.5, 7.0], 0.0)]
    s2 = scene_with(both)
    occluded, front = annotate(s2, s2.camera, render(s2))
    assert 0.2 < occluded["visibility"] < 0.95
    assert front["visibility"] == 1.0
    assert occluded["lidar_pts"] == occluded["segmentation_pts"] < alone["lidar_pts"]
    hidden = lambda m: back(m) + [(cuboid(4.0, 3.0, 1.0, m), [0.0, CAM_H - 1.5, 6.0], 0.0)]
    s3 = scene_with(hidden)
    gone = annotate(s3, s3.camera, render(s3))[0]
    assert gone["visibility"] == 0.0 and gone["bbox2D_tight"] == [-1.0] * 4 and gone["lidar_pts"] == 0


def test_tight_box_of_a_visible_cuboid_is_its_projection_on_pixel_centres():
    s = scene_with(lambda m: [(cuboid(2.5, 1.4, 1.6, m), [-0.8, CAM_H - 0.7, 9.0], 1.0)])
    ann = annotate(s, s.camera, render(s))[0]
    x1, y1, x2, y2 = ann["bbox2D_proj"]
    assert ann["bbox2D_tight"] == [np.ceil(x1), np.ceil(y1), np.floor(x2), np.floor(y2)]
    np.testing.assert_allclose(
        ann["bbox3D_cam"],
        cuboid_corners(np.array(ann["center_cam"]), np.array(ann["dimensions"]), np.array(ann["R_cam"]))[0],
        atol=1e-6,
    )


def test_truncation_is_the_fraction_of_the_silhouette_outside_the_image():
    s = scene_with(lambda m: [(cuboid(2.0, 1.5, 1.5, m), [2.9, CAM_H - 0.75, 6.0], 0.0)])
    ann = annotate(s, s.camera, render(s))[0]
    corners = s.objects[0].box.corners()
    hull = cv2.convexHull(s.camera.project(corners).astype(np.float32))[:, 0]
    img = np.array([[-0.5, -0.5], [319.5, -0.5], [319.5, 239.5], [-0.5, 239.5]], np.float32)
    inside, _ = cv2.intersectConvexConvex(hull, img)
    expected = 1.0 - inside / cv2.contourArea(hull)
    assert 0.2 < expected < 0.9
    assert ann["truncation"] == pytest.approx(expected, abs=0.02)
    assert ann["visibility"] == 1.0


@pytest.mark.parametrize("cat", [c for c in CATALOG], ids=lambda c: c.name)
def test_every_composite_lies_in_its_tight_box_and_is_not_a_plain_cuboid(cat):
    comp = build_composite(cat, np.random.default_rng(5), Materials())
    p = comp.mesh.positions().reshape(-1, 3)
    half = comp.dims[[2, 1, 0]] / 2
    assert np.all(np.abs(p) <= half + 1e-9)
    np.testing.assert_allclose(np.abs(p).max(axis=0), half, atol=1e-6)  # tight on every axis
    if cat.name not in ("box", "cereal box"):
        assert comp.mesh.n_tris > 12  # a composite of several primitives
    assert np.all(comp.dims > 0) and cat.category_id >= 0
    lhw = np.array(cat.mean_lhw)
    assert np.all(comp.dims[[2, 1, 0]] < 3.0 * lhw) and np.all(comp.dims[[2, 1, 0]] > 0.2 * lhw)


def test_objects_rest_on_the_ground_or_on_their_support():
    from refineany3d.synth.layout import sample_scene

    on_support = 0
    for i in range(12):
        scene = sample_scene("room", np.random.default_rng(i), 320, 240, allow_novel=True)
        for obj in scene.objects:
            lowest = float((obj.comp.mesh.positions().reshape(-1, 3) @ obj.R_w.T + obj.t_w)[:, 1].max())
            if obj.support < 0:
                assert lowest == pytest.approx(0.0, abs=1e-9)  # world y is down; the floor is y = 0
            else:
                sup = scene.objects[obj.support]
                assert lowest == pytest.approx(sup.top_y(), abs=1e-9)
                assert sup.footprint.contains(obj.footprint)
                on_support += 1
    assert on_support >= 2


def test_objects_hidden_completely_by_other_objects_are_left_out_and_counted():
    from refineany3d.synth.layout import drop_hidden

    s = scene_with(
        lambda m: [
            (cuboid(4.0, 3.0, 1.0, m), [0.0, CAM_H - 1.5, 6.0], 0.0),
            (cuboid(1.0, 1.0, 1.0, m), [0.0, CAM_H - 0.5, 12.0], 0.0),
            (cuboid(1.0, 1.0, 1.0, m), [5.5, CAM_H - 0.5, 12.0], 0.0),
        ]
    )
    drop_hidden(s)
    assert s.hidden_dropped == 1 and len(s.objects) == 2
    assert s.objects[1].box.center[0] == 5.5
    anns = annotate(s, s.camera, render(s))
    assert all(a["visibility"] > 0 for a in anns)

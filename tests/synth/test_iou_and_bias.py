"""At the demo resolution: IoU(tight, proj) > 0.7 for clean box-like rigid objects, lower for the
composites whose shape does not fill their cuboid, and the geometric-fitting bias that follows."""

from __future__ import annotations

import numpy as np
import pytest

from refineany3d.geometry import Box3D, iou_2d, projected_envelope, rotation_y
from refineany3d.geometry.camera import Camera
from refineany3d.synth.annotate import annotate
from refineany3d.synth.catalog import BY_NAME, REGIMES
from refineany3d.synth.layout import sample_scene
from refineany3d.synth.render import render
from refineany3d.synth.stats import fit_depth, is_clean

SCENES_PER_REGIME = 14


@pytest.fixture(scope="module")
def clean_objects():
    """(annotation, K) of clean objects (visibility 1, truncation 0) of scenes rendered at 640 x 480."""
    out = []
    for regime in REGIMES:
        for i in range(SCENES_PER_REGIME):
            scene = sample_scene(regime, np.random.default_rng(500 + i), 640, 480, allow_novel=True)
            out += [(a, scene.camera.K) for a in annotate(scene, scene.camera, render(scene)) if is_clean(a)]
    return out


def iou(a: dict) -> float:
    return float(iou_2d(np.array([a["bbox2D_tight"]]), np.array([a["bbox2D_proj"]]))[0, 0])


def test_unoccluded_box_like_rigid_objects_have_tight_proj_iou_above_0_7(clean_objects):
    boxy = [
        iou(a)
        for a, _ in clean_objects
        if BY_NAME[a["category_name"]].boxy and a["bbox2D_proj"][3] - a["bbox2D_proj"][1] >= 32
    ]
    assert len(boxy) >= 25
    assert np.mean(np.array(boxy) > 0.7) >= 0.95 and np.median(boxy) > 0.8


def test_composites_that_do_not_fill_their_cuboid_have_lower_iou(clean_objects):
    other = [iou(a) for a, _ in clean_objects if not BY_NAME[a["category_name"]].boxy]
    boxy = [iou(a) for a, _ in clean_objects if BY_NAME[a["category_name"]].boxy]
    assert len(other) >= 10 and np.median(other) < np.median(boxy) - 0.1


def test_fitting_the_projected_envelope_recovers_the_depth_but_the_tight_box_biases_it(clean_objects):
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    box = Box3D([1.0, 0.8, 12.0], [1.6, 1.5, 3.9], rotation_y(0.4))
    env = projected_envelope(box, Camera(K, 640, 480))
    assert fit_depth(box, K, env) == pytest.approx(12.0, rel=3e-3)  # sanity: exact target, exact depth
    errs = [
        (fit_depth(Box3D(a["center_cam"], a["dimensions"], a["R_cam"]), k, a["bbox2D_tight"]) - a["center_cam"][2])
        / a["center_cam"][2]
        for a, k in clean_objects
    ]
    assert np.median(errs) > 0.02  # the tight box is smaller than the cuboid's envelope: fits too far
    assert np.mean(np.abs(errs) > 0.05) > 0.3

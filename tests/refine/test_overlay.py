"""The ground overlay backend (refine.backends.overlay): per image a leave-one-out plane, drawn on every
render the inner backend sees; no overlay without a calibration for the sub-dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from refineany3d.actions import Action, Direction
from refineany3d.geometry import Box3D, Camera, projected_envelope
from refineany3d.refine import Decision, RefineObject
from refineany3d.refine.backends import BackendError, make_decider, spec_model_path
from refineany3d.refine.backends.overlay import GroundOverlayDecider
from refineany3d.refine.fusion import DatasetFusion, FusionModel
from refineany3d.refine.loop import refine_images
from refineany3d.refine.scene import GroundPrior
from refineany3d.render import CropTransform

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
SIZE = (640, 480)
HEIGHT = 1.6


class ImageRecorder:
    """An image backend that keeps the pictures it is shown and answers ok (test double of a model)."""

    name = "recorder-test"

    def __init__(self) -> None:
        self.images: list[np.ndarray] = []

    def decide(self, queries):
        self.images += [q.image for q in queries]
        return [Decision(Action(Direction.OK)) for _ in queries]


def street_objects(dataset: str) -> list[RefineObject]:
    """Four cars standing on a level ground 1.6 m below the camera."""
    out = []
    for x, z in [(-3.0, 12.0), (2.5, 18.0), (-4.0, 25.0), (3.0, 30.0)]:
        box = Box3D([x, HEIGHT - 0.75, z], [1.8, 1.5, 4.2], np.eye(3))
        env = projected_envelope(box, Camera(K, *SIZE))
        out.append(RefineObject(box, K, None, CropTransform.around_box(env), env, "car", None, SIZE, 0.9, dataset))
    return out


def fusion() -> FusionModel:
    return FusionModel({"SynthStreet": DatasetFusion(GroundPrior(HEIGHT, 0.1))}, None, {})


def cyan_pixels(img: np.ndarray) -> int:
    i = img.astype(int)
    return int(((i[..., 1] > 150) & (i[..., 2] > 150) & (i[..., 0] < 60)).sum())


def run(decider, objs) -> None:
    rgb = np.full((SIZE[1], SIZE[0], 3), 90, np.uint8)
    refine_images([(rgb, list(enumerate(objs)))], decider, n=len(objs), t_max=2)


def test_every_render_shows_the_leave_one_out_plane():
    inner = ImageRecorder()
    decider = GroundOverlayDecider(inner, fusion())
    objs = street_objects("SynthStreet")
    run(decider, objs)
    assert decider.name == "recorder-test+ground" and len(inner.images) == 4  # ok at the first call
    assert all(cyan_pixels(im) > 100 for im in inner.images)  # the horizon crosses every crop
    for o in objs:  # each plane fitted on the 3 other cars: the true ground
        assert o.scene.n_boxes == 3 and o.scene.ground.height == pytest.approx(HEIGHT, abs=0.02)
        np.testing.assert_allclose(o.scene.ground.normal, [0.0, 1.0, 0.0], atol=0.01)


def test_no_calibration_for_the_sub_dataset_means_no_overlay():
    inner, plain = ImageRecorder(), ImageRecorder()
    run(GroundOverlayDecider(inner, fusion()), street_objects("SynthRoom"))
    run(plain, street_objects("SynthRoom"))
    for a, b in zip(inner.images, plain.images):
        np.testing.assert_array_equal(a, b)


def test_the_spec_names_a_calibration_and_an_image_backend(tmp_path):
    path = tmp_path / "fusion.json"
    path.write_text(json.dumps(fusion().to_json()))
    d = make_decider(f"ground:{path},random")
    assert isinstance(d, GroundOverlayDecider) and d.name.endswith("+ground")
    assert spec_model_path(f"ground:{path},vlm:models/refiner").as_posix() == "models/refiner"
    with pytest.raises(BackendError, match="ground:<fusion"):
        make_decider(f"ground:{path}")
    with pytest.raises(ValueError, match="does not look at images"):
        make_decider(f"ground:{path},fusion:{path}")

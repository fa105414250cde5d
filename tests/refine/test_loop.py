"""Loop invariants: only depth (along the ray) changes, ok stops, T_max caps, forced-K runs K."""

import numpy as np
import pytest

from refineany3d.actions import ALL_ACTIONS, target_action
from refineany3d.geometry import Box3D, Camera, projected_envelope, rotation_y
from refineany3d.refine import Decision, RefineObject, refine_objects
from refineany3d.render import CropTransform

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


class ScriptedDecider:
    """Replays a fixed action per call, to test the loop's bookkeeping (not a model)."""

    name = "scripted-test"

    def __init__(self, script):
        self.script, self.calls, self.batch_sizes = list(script), 0, []

    def decide(self, queries):
        self.batch_sizes.append(len(queries))
        action = self.script[min(self.calls, len(self.script) - 1)]
        self.calls += 1
        return [Decision(action) for _ in queries]


class GTDirectionDecider:
    """Reads the GT depth to choose the slot action of the current error (test double)."""

    name = "gt-direction-test"

    def decide(self, queries):
        return [Decision(target_action((q.box.depth - q.gt_depth) / q.box.s_obj)) for q in queries]


def make_obj(depth=12.0, gt=10.0):
    box = Box3D([1.5, 0.8, depth], [1.6, 1.5, 3.9], rotation_y(0.4))
    t = CropTransform.around_box(projected_envelope(box.with_depth(gt), Camera(K, 640, 480)))
    return RefineObject(box, K, np.zeros((336, 336, 3), np.uint8), t, gt_depth=gt)


def test_only_depth_changes_along_the_ray():
    obj = make_obj()
    res = refine_objects([obj], ScriptedDecider([ALL_ACTIONS[1], ALL_ACTIONS[0]]), t_max=2)[0]
    np.testing.assert_array_equal(res.box.dims, obj.box.dims)
    np.testing.assert_array_equal(res.box.R, obj.box.R)
    np.testing.assert_allclose(res.box.center / res.box.depth, obj.box.center / obj.box.depth)
    s = obj.box.s_obj
    assert res.depths == pytest.approx([12.0, 12.0 - 0.55 * s, 12.0 - 0.75 * s])
    assert res.tokens == ["<depth_closer><step_medium>", "<depth_closer><step_small>"] and res.exit_step == 0


class CountingDecider(GTDirectionDecider):
    """Records the size of every batch it is given."""

    def __init__(self):
        self.batches: list[int] = []

    def decide(self, queries):
        self.batches.append(len(queries))
        return super().decide(queries)


def test_ok_stops_an_object_and_batches_only_active_ones():
    objs = [make_obj(), make_obj(depth=10.0)]
    dec = CountingDecider()
    res = refine_objects(objs, dec, t_max=2)
    assert res[1].tokens == ["<depth_ok>"] and res[1].exit_step == 1 and res[1].depths == [10.0, 10.0]
    assert res[0].n_calls == 2 and res[0].exit_step == 0  # still moving at the cap
    assert dec.batches == [2, 1]  # one call for both, then only the object still active


class NoImageDecider(GTDirectionDecider):
    needs_image = False

    def decide(self, queries):
        assert all(q.image is None for q in queries)  # nothing rendered for a non-visual backend
        return super().decide(queries)


def test_refine_images_streams_crops_in_chunks_and_releases_them():
    from refineany3d.refine.loop import refine_images

    rgb = np.zeros((480, 640, 3), np.uint8)
    objs = [make_obj(depth=10.0 + 0.5 * k) for k in range(7)]
    for o in objs:
        o.crop = None  # as refine.predictions builds them: transform only
    alive, _seen = [], []

    class Watch(CountingDecider):
        def decide(self, queries):
            alive.append(sum(o.crop is not None for o in objs))  # crops held while this chunk refines
            return super().decide(queries)

    dec = Watch()
    images = [(rgb, list(enumerate(objs[:5]))), (rgb, [(5 + i, o) for i, o in enumerate(objs[5:])])]
    res = refine_images(iter(images), dec, 7, t_max=2, chunk=3)
    assert [r is not None for r in res] == [True] * 7
    assert max(alive) <= 3 and all(o.crop is None for o in objs)  # bounded by the chunk, then released
    assert dec.batches[0] == 3
    res2 = refine_images(iter([(rgb, list(enumerate(objs)))]), NoImageDecider(), 7, t_max=2, chunk=3)
    assert [r.depths for r in res2] == [r.depths for r in res] and all(o.crop is None for o in objs)


def test_t_max_caps_and_forced_steps_run_exactly_k():
    dec = ScriptedDecider([ALL_ACTIONS[6]])
    assert refine_objects([make_obj()], dec, t_max=2)[0].n_calls == 1
    dec = ScriptedDecider([ALL_ACTIONS[6]])
    res = refine_objects([make_obj()], dec, forced_steps=4)[0]
    assert res.n_calls == 4 and res.depths == [12.0] * 5 and res.exit_step == 0
    dec = ScriptedDecider([ALL_ACTIONS[3]])
    assert refine_objects([make_obj()], dec, t_max=2)[0].n_calls == 2
    assert refine_objects([make_obj()], ScriptedDecider([ALL_ACTIONS[3]]), forced_steps=0)[0].n_calls == 0


def test_backend_depth_jump_and_min_depth():
    class Jump:
        name = "jump-test"

        def decide(self, queries):
            return [Decision(ALL_ACTIONS[0], depth=-5.0) for _ in queries]

    res = refine_objects([make_obj()], Jump(), t_max=1)[0]
    assert res.box.depth == pytest.approx(0.1)


def test_a_steps_queries_render_into_one_buffer_exactly_as_one_by_one():
    from refineany3d.refine.loop import make_queries, make_query

    objs = [make_obj(depth=d) for d in (9.0, 11.0, 14.0)]
    for o in objs:
        o.crop = np.random.default_rng(1).integers(0, 256, (336, 336, 3), dtype=np.uint8)
    boxes = [o.box.with_depth(o.box.depth * 1.05) for o in objs]
    batch = make_queries(objs, boxes)
    for q, o, b in zip(batch, objs, boxes):
        assert np.array_equal(q.image, make_query(o, b).image)
        assert not np.array_equal(q.image, o.crop)  # the wireframe is in the buffer
    assert all(q.image.base is batch[0].image.base for q in batch)
    assert [q.image for q in make_queries(objs, boxes, render=False)] == [None] * 3


def test_moving_a_box_keeps_its_dims_and_rotation_and_still_refuses_bad_depths():
    from refineany3d.errors import GeometryError

    box = Box3D([1.5, 0.8, 10.0], [1.6, 1.5, 3.9], rotation_y(0.4))
    moved = box.with_depth(12.5)
    assert np.array_equal(moved.center, Box3D(box.center * 1.25, box.dims, box.R).center)
    assert np.array_equal(moved.dims, box.dims) and np.array_equal(moved.R, box.R)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(GeometryError):
            box.with_depth(bad)

"""The `vlm` and `vllm` decide backends; the latter against an OpenAI-schema server on 127.0.0.1."""

from __future__ import annotations

import numpy as np
import pytest

from refineany3d.actions import ALL_ACTIONS
from refineany3d.geometry.box import Box3D
from refineany3d.refine import Decider, RefineObject, refine_objects
from refineany3d.refine.base import Query
from refineany3d.render import CropTransform
from refineany3d.vlm.backend import ServerConfigError, VLLMDecider, VLLMUnavailable, VLMDecider, make_vlm_decider
from refineany3d.vlm.data import render_example
from refineany3d.vlm.serve import VLMServer


@pytest.fixture(scope="module")
def queries(vlm_data, train_examples):
    examples, _ = train_examples
    out = []
    for e in examples[::7][:4]:
        row = e.row
        box = Box3D(row["center_cam"], row["dimensions"], row["R_cam"])
        out.append(
            Query(
                render_example(row, vlm_data["crops"]),
                box,
                np.asarray(row["K"]).reshape(3, 3),
                CropTransform.from_dict(row),
            )
        )
    return out


@pytest.fixture(scope="module")
def server(refiner_dir):
    srv = VLMServer(refiner_dir, port=0, model_name="refiner").start()
    yield srv
    srv.stop()


def test_vlm_backend_runs_the_refinement_loop(refiner_dir, vlm_data, train_examples):
    dec = VLMDecider(refiner_dir, max_cot_tokens=6, batch_size=4, device="cpu")
    assert isinstance(dec, Decider) and dec.name == "vlm-tiny:refiner"
    examples, _ = train_examples
    objs = []
    for e in examples[:3]:
        row = e.row
        from refineany3d.curation.perturb import read_crop

        objs.append(
            RefineObject(
                Box3D(row["center_cam"], row["dimensions"], row["R_cam"]),
                np.asarray(row["K"]).reshape(3, 3),
                read_crop(vlm_data["crops"], row["crop_path"]),
                CropTransform.from_dict(row),
            )
        )
    res = refine_objects(objs, dec, t_max=2)
    assert all(1 <= r.n_calls <= 2 and all(t in {a.tokens for a in ALL_ACTIONS} for t in r.tokens) for r in res)
    assert dec.describe()["label"].startswith("tiny random-init") and dec.stats["invalid"] == 0


@pytest.mark.parametrize("use_cot", [True, False])
def test_vllm_backend_matches_the_local_model_through_the_server(refiner_dir, server, queries, use_cot):
    local = VLMDecider(refiner_dir, use_cot=use_cot, max_cot_tokens=6, device="cpu")
    remote = VLLMDecider(
        server.base_url, "refiner", contract=refiner_dir, use_cot=use_cot, max_cot_tokens=6, concurrency=2, timeout_s=60
    )
    got, want = remote.decide(queries), local.decide(queries)
    assert [d.action for d in got] == [d.action for d in want]
    assert remote.stats["malformed"] == 0 and remote.stats["fallback_ok"] == 0
    remote.close()


def test_vllm_backend_retries_transient_failures(refiner_dir, queries):
    srv = VLMServer(refiner_dir, port=0, fail_first=2).start()
    try:
        dec = VLLMDecider(srv.base_url, "refiner", contract=refiner_dir, use_cot=False, max_retries=3, backoff_s=0.01)
        assert dec.decide(queries[:1])[0].action in ALL_ACTIONS
        assert dec.stats["retries"] == 2 and dec.stats["requests"] == 3
        none = VLLMDecider(srv.base_url, "refiner", contract=refiner_dir, use_cot=False, max_retries=0)
        srv.fail_first = srv.requests + 1
        with pytest.raises(VLLMUnavailable, match="1 tries"):
            none.decide(queries[:1])
    finally:
        srv.stop()


def test_vllm_backend_times_out_and_reports_config_errors(refiner_dir, queries, server):
    slow = VLMServer(refiner_dir, port=0, delay_s=1.5).start()
    try:
        dec = VLLMDecider(
            slow.base_url, "refiner", contract=refiner_dir, use_cot=False, timeout_s=0.3, max_retries=1, backoff_s=0.01
        )
        with pytest.raises(VLLMUnavailable, match="Timeout"):
            dec.decide(queries[:1])
    finally:
        slow.stop()
    wrong = VLLMDecider(server.base_url, "no-such-model", contract=refiner_dir, use_cot=False)
    with pytest.raises(ServerConfigError, match="404"):
        wrong.decide(queries[:1])
    dead = VLLMDecider("http://127.0.0.1:9/v1", "refiner", contract=refiner_dir, max_retries=1, backoff_s=0.01)
    with pytest.raises(VLLMUnavailable):
        dead.decide(queries[:1])


def test_specs_and_the_refine_registry(refiner_dir):
    from refineany3d.refine.backends import make_decider

    assert make_decider(f"vlm:{refiner_dir}", threads=1).name == "vlm-tiny:refiner"
    assert make_decider(f"vllm:http://127.0.0.1:9/v1,{refiner_dir},refiner").name == "vllm-tiny:refiner"
    assert make_vlm_decider("geometric") is None
    assert make_vlm_decider(f"vlm-nocot:{refiner_dir}", device="cpu").name == "vlm-tiny:refiner:no-cot"
    assert make_vlm_decider("vllm:http://127.0.0.1:9/v1", contract=refiner_dir).name == "vllm-tiny:refiner"

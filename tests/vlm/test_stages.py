"""The three DVC stage CLIs end to end on the fixture; Stage 2 as a 2-process torchrun (gloo, CPU)
job: the distributed path (DDP gradient all-reduce) works and the replicas stay in sync."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]

VLM = {
    "recipe": "paper",  # the stages given below, not the tiny model's from-scratch defaults
    "batch_size": 4,
    "max_cot_tokens": 8,
    "eval_max_samples": 9,
    "decode_batch_size": 9,
    "cpu_threads": 1,
    "stage1": {"subsample": 0.5, "max_steps": 2},
    "stage2": {"lr": 1e-3, "max_steps": 3},
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_stage_clis_with_a_two_process_stage2(vlm_data, tmp_path):
    from stages import export_vlm, train_stage1

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"vlm": VLM, "refine": {"t_max": 2}}))
    data = ["--samples", str(vlm_data["samples"]), "--cot", str(vlm_data["cot"]), "--crops", str(vlm_data["crops"])]
    train_stage1.main(
        ["--params", str(params), *data, "--out", str(tmp_path / "stage1"), "--metrics", str(tmp_path / "s1.json")]
    )
    s1 = json.loads((tmp_path / "s1.json").read_text())
    assert s1["stage"] == 1 and s1["steps"] == 2 and s1["label"].startswith("tiny random-init")

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        str(free_port()),
        "-m",
        "stages.train_stage2",
        "--params",
        str(params),
        *data,
        "--init",
        str(tmp_path / "stage1"),
        "--out",
        str(tmp_path / "stage2"),
        "--metrics",
        str(tmp_path / "s2.json"),
    ]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    run = json.loads((tmp_path / "stage2" / "run.json").read_text())
    assert run["world_size"] == 2 and run["steps"] == 3 and run["effective_batch"] == 8
    assert run["replica_max_abs_diff"] == 0.0  # both processes hold the same weights after 3 all-reduced steps
    s2 = json.loads((tmp_path / "s2.json").read_text())
    assert s2["lr"] == 1e-3 and s2["train_s"] > 0  # the metrics say what trained and how long
    ev = s2["eval"]
    assert ev["split"] == "val" and ev["n"] == 9
    for mode in ("with_cot", "without_cot"):
        assert 0.0 <= ev[mode]["full_acc"] <= ev[mode]["dir_acc"] <= 1.0 and ev[mode]["valid_rate"] == 1.0
    assert ev["without_cot"]["mean_generated_tokens"] <= 2

    export_vlm.main(
        [
            "--params",
            str(params),
            "--model",
            str(tmp_path / "stage2"),
            "--out",
            str(tmp_path / "refiner"),
            "--metrics",
            str(tmp_path / "export.json"),
        ]
    )
    ex = json.loads((tmp_path / "export.json").read_text())
    assert ex["contract"]["t_max"] == 2 and ex["self_check"]["action"]


def test_the_cot_twin_is_the_recipe_trained_on_every_cot_and_decoded_with_it():
    from refineany3d.config import VLMConfig
    from refineany3d.vlm.pipeline import VARIANTS, cot_twin

    base = VLMConfig()  # the tiny model's from-scratch recipe: trains on the bare Action line
    twin = cot_twin(base)
    b, r = base.resolved(), twin.resolved()
    assert not base.trains_cot() and twin.trains_cot()
    assert r.use_cot and r.infer_use_cot and r.stage2.cot_share == 1.0
    assert (r.stage2.lr, r.stage2.epochs, r.stage2.unfreeze_vision, r.max_pixels, r.seed) == (
        b.stage2.lr,
        b.stage2.epochs,
        b.stage2.unfreeze_vision,
        b.max_pixels,
        b.seed,
    )
    assert VARIANTS["recipe"](base) is base and r.resolved() == r

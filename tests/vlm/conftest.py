"""Shared fixtures of the VLM tests: a small samples/cot/crops fixture in the data contract's
format, the tiny random Qwen3-VL, and Stage-1 / Stage-2 / exported folders trained once per session
(a few optimiser steps each; the tiny model is ~1 M parameters, CPU only, no hub access)."""

from __future__ import annotations

import os

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import pytest  # noqa: E402
import torch  # noqa: E402

# One intra-op thread: the 2 CI cores are shared, and OpenMP oversubscription under contention
# made a tiny-model step 5-10x slower than single-threaded (measured here).
torch.set_num_threads(1)

from refineany3d.config import VLMConfig, VLMStage1Config, VLMStage2Config  # noqa: E402
from refineany3d.vlm.data import load_examples  # noqa: E402
from refineany3d.vlm.fixtures import write_fixture  # noqa: E402
from refineany3d.vlm.tokens import get_scheme  # noqa: E402


def small_cfg(**kw) -> VLMConfig:
    """A test config: tiny model, batch 4, short stages given explicitly (recipe "paper": these stage1 /
    stage2 values, not the from-scratch defaults)."""
    base = dict(
        recipe="paper",
        batch_size=4,
        max_cot_tokens=12,
        decode_batch_size=8,
        eval_max_samples=9,
        stage1=VLMStage1Config(subsample=1.0, max_steps=3, weight_decay=0.1),
        stage2=VLMStage2Config(lr=2e-3, max_steps=3),
    )
    base.update(kw)
    return VLMConfig(**base)


@pytest.fixture(scope="session")
def vlm_data(tmp_path_factory):
    """4 train objects x 9 slots + 1 val object (45 samples) with crops and CoT."""
    return write_fixture(tmp_path_factory.mktemp("vlm_data"), n_objects=4, seed=0, val_objects=1)


@pytest.fixture(scope="session")
def train_examples(vlm_data):
    return load_examples(vlm_data["samples"], vlm_data["cot"], get_scheme("factored"), True, split="train")


@pytest.fixture(scope="session")
def tiny_base(tmp_path_factory):
    from refineany3d.vlm.builder import build_tiny

    return build_tiny(tmp_path_factory.mktemp("tiny") / "base", VLMConfig().tiny, seed=0)


@pytest.fixture(scope="session")
def stage1_dir(tmp_path_factory, vlm_data, train_examples):
    from refineany3d.vlm.train import train_vlm_stage

    examples, counts = train_examples
    out = tmp_path_factory.mktemp("s1") / "stage1"
    train_vlm_stage(1, small_cfg(), examples, counts, vlm_data["crops"], out, corpus=[e.answer for e in examples])
    return out


@pytest.fixture(scope="session")
def stage2_dir(tmp_path_factory, vlm_data, train_examples, stage1_dir):
    from refineany3d.vlm.train import train_vlm_stage

    examples, counts = train_examples
    out = tmp_path_factory.mktemp("s2") / "stage2"
    train_vlm_stage(2, small_cfg(), examples, counts, vlm_data["crops"], out, init_dir=stage1_dir)
    return out


@pytest.fixture(scope="session")
def refiner_dir(tmp_path_factory, stage2_dir):
    from refineany3d.vlm.export import export_refiner

    out = tmp_path_factory.mktemp("refiner") / "refiner"
    export_refiner(stage2_dir, out, t_max=2)
    return out


@pytest.fixture(scope="session")
def make_cfg():
    """small_cfg as a fixture (test modules here are not a package)."""
    return small_cfg

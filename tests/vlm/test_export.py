"""The exported refiner folder: servable HF files + the action-token contract."""

from __future__ import annotations

import json

import torch
from safetensors import safe_open

from refineany3d.actions import STEP_ALPHA


def test_export_writes_a_servable_folder_with_the_contract(refiner_dir):
    for name in (
        "config.json",
        "model.safetensors",
        "tokenizer.json",
        "tokenizer_config.json",
        "processor_config.json",
        "chat_template.jinja",
        "generation_config.json",
        "action_tokens.json",
        "run.json",
    ):
        assert (refiner_dir / name).is_file(), name
    c = json.loads((refiner_dir / "action_tokens.json").read_text())
    assert c["scheme"] == "factored" and c["t_max"] == 2 and c["image_side"] == 320
    assert [t["token"] for t in c["tokens"]] == [
        "<depth_closer>",
        "<depth_ok>",
        "<depth_farther>",
        "<step_small>",
        "<step_medium>",
        "<step_large>",
    ]
    assert [t.get("direction") for t in c["tokens"][:3]] == [-1, 0, 1]
    assert [t["alpha"] for t in c["tokens"][3:]] == list(STEP_ALPHA)
    assert c["label"].startswith("tiny random-init") and c["tiny_model"]
    gen = json.loads((refiner_dir / "generation_config.json").read_text())
    assert gen["eos_token_id"] == [c["end_of_turn"]["id"]] and gen["do_sample"] is False
    run = json.loads((refiner_dir / "run.json").read_text())
    assert run["environment"]["git_sha"] and "<|im_start|>user" in run["prompt_template"]


def test_the_export_reloads_offline_with_the_auto_classes(refiner_dir):
    from transformers import AutoModelForImageTextToText, AutoProcessor

    c = json.loads((refiner_dir / "action_tokens.json").read_text())
    proc = AutoProcessor.from_pretrained(refiner_dir, local_files_only=True)
    model = AutoModelForImageTextToText.from_pretrained(refiner_dir, local_files_only=True)
    for t in c["tokens"] + [c["end_of_turn"]]:
        assert proc.tokenizer.encode(t["token"], add_special_tokens=False) == [t["id"]]
    assert proc.image_processor.size == {"shortest_edge": 320 * 320, "longest_edge": 320 * 320}
    assert model.get_input_embeddings().weight.shape[0] > max(t["id"] for t in c["tokens"])
    with safe_open(refiner_dir / "model.safetensors", "pt") as f:
        assert f.get_tensor("lm_head.weight").dtype == torch.float32  # the tiny model exports fp32


def test_a_model_that_saw_no_cot_in_stage_2_is_not_served_with_one():
    from refineany3d.vlm.export import trained_with_cot

    assert trained_with_cot({"use_cot": True, "stage2": {"cot_share": 1.0}})
    assert trained_with_cot({"use_cot": True, "stage2": {"cot_share": 0.5}})
    assert not trained_with_cot({"use_cot": True, "stage2": {"cot_share": 0.0}})  # the tiny from-scratch recipe
    assert not trained_with_cot({"use_cot": False, "stage2": {"cot_share": 1.0}})
    assert trained_with_cot({"use_cot": True})  # a folder from before cot_share: every sample had its CoT

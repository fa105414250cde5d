"""The tiny Qwen3-VL folder, the action tokens (single ids, padded vocabulary, init), image sizing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from refineany3d.actions import ACTION_TOKENS, ALL_ACTIONS, action_line
from refineany3d.config import TinyVLMConfig
from refineany3d.vlm.builder import build_tiny, load_vlm
from refineany3d.vlm.prompt import check_grid, configure_image_processor, image_side, prepare_image
from refineany3d.vlm.tokens import FACTORED_PHRASES, SCHEMES, add_action_tokens, get_scheme, resolve_vocab


def test_tiny_folder_is_an_ordinary_qwen3vl_checkpoint(tiny_base):
    model, proc = load_vlm(tiny_base)
    assert type(model).__name__ == "Qwen3VLForConditionalGeneration"
    assert type(proc).__name__ == "Qwen3VLProcessor"
    assert (tiny_base / "model.safetensors").is_file() and (tiny_base / "chat_template.jinja").is_file()
    n = sum(p.numel() for p in model.parameters())
    assert 0.5e6 < n < 2.5e6, n
    assert model.config.tie_word_embeddings is False
    # the Qwen2 pre-tokenizer: its split regex, digits one by one, a space before a digit on its own
    from transformers.models.qwen2.tokenization_qwen2 import PRETOKENIZE_REGEX

    assert PRETOKENIZE_REGEX[:40] in str(proc.tokenizer.backend_tokenizer.pre_tokenizer)
    assert proc.tokenizer.tokenize("depth 123")[-4:] == ["Ġ", "1", "2", "3"]
    assert model.get_input_embeddings().weight.shape[0] >= len(proc.tokenizer) + 64  # padded rows, like Qwen3-VL


def test_tokens_are_single_ids_and_survive_save_and_load(tiny_base, tmp_path):
    model, proc = load_vlm(tiny_base)
    rows = model.get_input_embeddings().weight.shape[0]
    info = add_action_tokens(model, proc.tokenizer, get_scheme("factored"))
    assert not info["resized"] and model.get_input_embeddings().weight.shape[0] == rows  # ids in the padded rows
    assert max(info["ids"]) < rows
    model.save_pretrained(tmp_path / "m")
    proc.save_pretrained(tmp_path / "m")
    model2, proc2 = load_vlm(tmp_path / "m")
    vocab = resolve_vocab(proc2.tokenizer, get_scheme("factored"))
    assert list(vocab.dir_ids + vocab.mag_ids) == info["ids"]
    for tok in ACTION_TOKENS:
        assert len(proc2.tokenizer.encode(tok, add_special_tokens=False)) == 1
    ids = proc2.tokenizer.encode(action_line(ALL_ACTIONS[1]), add_special_tokens=False)
    assert ids[-2:] == [vocab.dir_ids[0], vocab.mag_ids[1]]
    for name, p in model.state_dict().items():
        assert torch.equal(p, model2.state_dict()[name]), name


def test_semantic_init_is_the_mean_of_the_phrase_rows_in_both_matrices(tiny_base):
    model, proc = load_vlm(tiny_base)
    emb0 = model.get_input_embeddings().weight.detach().clone()
    head0 = model.get_output_embeddings().weight.detach().clone()
    info = add_action_tokens(model, proc.tokenizer, get_scheme("factored"), "semantic")
    emb, head = model.get_input_embeddings().weight, model.get_output_embeddings().weight
    for tok, tid in zip(ACTION_TOKENS, info["ids"]):
        src = proc.tokenizer.encode(FACTORED_PHRASES[tok], add_special_tokens=False)
        assert src == info["init_sources"][tok] and len(src) >= 2
        torch.testing.assert_close(emb[tid], emb0[src].mean(0))
        torch.testing.assert_close(head[tid], head0[src].mean(0))
    assert torch.equal(emb[: min(info["ids"])], emb0[: min(info["ids"])])  # old rows untouched


def test_anchor_and_random_init(tiny_base):
    model, proc = load_vlm(tiny_base)
    info = add_action_tokens(model, proc.tokenizer, get_scheme("factored"), "anchor", anchor_word="depth")
    rows = model.get_input_embeddings().weight[info["ids"]]
    assert torch.equal(rows, rows[:1].expand_as(rows))  # all six copy "depth"
    model, proc = load_vlm(tiny_base)
    info = add_action_tokens(model, proc.tokenizer, get_scheme("factored"), "random", seed=3)
    rows = model.get_input_embeddings().weight[info["ids"]]
    assert torch.linalg.matrix_rank(rows) == 6


def test_joint_and_plain_schemes(tiny_base):
    model, proc = load_vlm(tiny_base)
    info = add_action_tokens(model, proc.tokenizer, get_scheme("joint"))
    assert len(info["ids"]) == 7 and len(set(info["ids"])) == 7
    vocab = resolve_vocab(proc.tokenizer, get_scheme("joint"))
    assert vocab.action_from_ids([5, vocab.joint_ids[4]]) == ALL_ACTIONS[4]
    plain = get_scheme("plain")
    for a in ALL_ACTIONS:
        assert plain.parse("blah\n" + plain.action_line(a)) == a
        assert SCHEMES["joint"].parse(SCHEMES["joint"].action_line(a)) == a
    with pytest.raises(ValueError):
        plain.parse("Action: sideways")


def test_a_vocabulary_without_spare_rows_grows_and_never_shrinks(tmp_path):
    folder = build_tiny(tmp_path / "exact", TinyVLMConfig(reserved_rows=0, pad_vocab_to=1), seed=1)
    model, proc = load_vlm(folder)
    before = model.get_input_embeddings().weight.detach().clone()
    info = add_action_tokens(model, proc.tokenizer, get_scheme("factored"))
    after = model.get_input_embeddings().weight
    assert info["resized"] and after.shape[0] >= max(info["ids"]) + 1 and after.shape[0] % 64 == 0
    assert model.get_output_embeddings().weight.shape[0] == after.shape[0]
    assert torch.equal(after[: before.shape[0]], before)
    with pytest.raises(ValueError, match="already"):
        add_action_tokens(model, proc.tokenizer, get_scheme("factored"))


def test_no_silent_resize(tiny_base):
    _, proc = load_vlm(tiny_base)
    side = image_side(102400, 336, 32)
    assert side == 320 and image_side(352 * 352, 352, 32) == 352 and image_side(60000, 336, 32) == 224
    configure_image_processor(proc, side)
    img = prepare_image(np.zeros((336, 336, 3), np.uint8), side)
    assert img.shape == (320, 320, 3)
    enc = proc.image_processor(images=[img], return_tensors="pt")
    check_grid(enc["image_grid_thw"], side, 16)
    assert enc["image_grid_thw"].tolist() == [[1, 20, 20]]
    with pytest.raises(RuntimeError, match="resized"):
        check_grid(
            proc.image_processor(images=[np.zeros((336, 336, 3), np.uint8)], return_tensors="pt")["image_grid_thw"],
            336,
            16,
        )

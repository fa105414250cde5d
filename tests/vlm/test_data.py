"""Examples, label masking, collation, stratified subsampling."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from refineany3d.errors import DataError
from refineany3d.vlm.builder import load_vlm
from refineany3d.vlm.data import Encoder, VLMDataset, collate, load_examples, stratified_subsample
from refineany3d.vlm.tokens import add_action_tokens, get_scheme


@pytest.fixture(scope="module")
def encoder(tiny_base):
    model, proc = load_vlm(tiny_base)
    add_action_tokens(model, proc.tokenizer, get_scheme("factored"))
    return Encoder(proc, get_scheme("factored"), 102400)


def test_examples_join_samples_and_cot(vlm_data, train_examples):
    examples, counts = train_examples
    assert counts == {"split": "train", "samples": 36, "examples": 36, "without_cot": 0}
    ex = examples[0]
    assert ex.answer.endswith("\n" + f"Action: {ex.action.tokens}")
    no_cot, _ = load_examples(vlm_data["samples"], None, get_scheme("factored"), False)
    assert all(e.answer == f"Action: {e.action.tokens}" for e in no_cot)
    joint, _ = load_examples(vlm_data["samples"], vlm_data["cot"], get_scheme("joint"), True)
    assert joint[0].answer.splitlines()[-1].startswith("Action: <act_")


def test_cot_share_trains_a_fixed_share_on_the_cot_and_the_rest_on_the_bare_action_line(vlm_data):
    scheme = get_scheme("factored")
    full, _ = load_examples(vlm_data["samples"], vlm_data["cot"], scheme, True)
    mixed, counts = load_examples(vlm_data["samples"], vlm_data["cot"], scheme, True, "train", 0.5, 3)
    bare = [e for e in mixed if e.answer == f"Action: {e.action.tokens}"]
    assert counts["action_only"] == len(bare) and counts["cot_share"] == 0.5 and len(mixed) == len(full)
    assert 0 < len(bare) < len(mixed)  # 36 samples: both kinds occur
    cot_answers = {e.sample_id: e.answer for e in full}
    assert all(e.answer == cot_answers[e.sample_id] for e in mixed if e not in bare)
    again, _ = load_examples(vlm_data["samples"], vlm_data["cot"], scheme, True, "train", 0.5, 3)
    assert [e.answer for e in again] == [e.answer for e in mixed]  # the draw is fixed by (seed, sample_id)
    other, _ = load_examples(vlm_data["samples"], vlm_data["cot"], scheme, True, "train", 0.5, 4)
    assert [e.answer for e in other] != [e.answer for e in mixed]
    none, counts0 = load_examples(vlm_data["samples"], vlm_data["cot"], scheme, True, "train", 0.0)
    assert counts0["action_only"] == len(none) and all(e.answer == f"Action: {e.action.tokens}" for e in none)


def test_missing_cot_rows_are_counted_and_a_wrong_action_line_is_an_error(vlm_data, tmp_path):
    cot = pq.read_table(vlm_data["cot"]).to_pylist()
    pq.write_table(pa.Table.from_pylist(cot[2:]), tmp_path / "cot.parquet")
    examples, counts = load_examples(vlm_data["samples"], tmp_path / "cot.parquet", get_scheme("factored"), True)
    assert counts["samples"] == counts["examples"] + counts["without_cot"] and counts["without_cot"] == 2
    other = "Action: <depth_ok>" if "closer" in cot[0]["action_line"] else "Action: <depth_closer><step_small>"
    cot[0]["action_line"] = other
    pq.write_table(pa.Table.from_pylist(cot), tmp_path / "bad.parquet")
    with pytest.raises(DataError, match=cot[0]["sample_id"]):
        load_examples(vlm_data["samples"], tmp_path / "bad.parquet", get_scheme("factored"), True)


def test_prompt_is_masked_and_the_whole_answer_is_supervised(encoder, vlm_data, train_examples):
    examples, _ = train_examples
    item = VLMDataset(examples[:1], vlm_data["crops"], encoder)[0]
    tok = encoder.processor.tokenizer
    sup = item["labels"] != -100
    n_prompt = int((~sup).sum())
    assert not sup[:n_prompt].any() and sup[n_prompt:].all()  # one contiguous answer span at the end
    assert tok.decode(item["input_ids"][sup]) == examples[0].answer + "<|im_end|>"
    assert int(item["mm_token_type_ids"].sum()) == 100  # 320x320 -> 20x20 patches -> 100 merged image tokens
    assert not item["mm_token_type_ids"][sup].any()
    assert item["pixel_values"].shape == (400, 1536) and item["image_grid_thw"].tolist() == [[1, 20, 20]]


def test_collate_pads_right_for_training_and_left_for_decoding(encoder, vlm_data, train_examples):
    examples, _ = train_examples
    ds = VLMDataset([examples[0], examples[6]], vlm_data["crops"], encoder)
    items = [ds[0], ds[1]]
    pad = encoder.processor.tokenizer.pad_token_id
    b = collate(items, pad)
    width = max(len(i["input_ids"]) for i in items)
    assert b["input_ids"].shape == (2, width) and b["labels"].shape == (2, width)
    assert b["pixel_values"].shape == (800, 1536) and b["image_grid_thw"].shape == (2, 3)
    short = int(torch.tensor([len(i["input_ids"]) for i in items]).argmin())
    n = len(items[short]["input_ids"])
    assert (b["labels"][short, n:] == -100).all() and (b["attention_mask"][short, n:] == 0).all()
    left = collate(items, pad, padding_side="left")
    assert (left["attention_mask"][short, : width - n] == 0).all()
    assert torch.equal(left["input_ids"][short, width - n :], items[short]["input_ids"])


def test_stratified_subsample_keeps_every_action(train_examples):
    examples, _ = train_examples
    sub = stratified_subsample(examples, 0.3, seed=0)
    assert {e.action.index for e in sub} == {e.action.index for e in examples}
    assert len(sub) < len(examples) and sub == stratified_subsample(examples, 0.3, seed=0)

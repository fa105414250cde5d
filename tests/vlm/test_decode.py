"""Constrained decoding always yields a valid action; batched (left-padded) = one by one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from refineany3d.actions import ALL_ACTIONS
from refineany3d.vlm.builder import load_vlm
from refineany3d.vlm.data import Encoder, render_example
from refineany3d.vlm.decode import ActionGrammar, decode_images
from refineany3d.vlm.runtime import VLMRuntime
from refineany3d.vlm.tokens import ActionVocab, add_action_tokens, get_scheme, resolve_vocab

VOCAB = ActionVocab("factored", end_id=2, dir_ids=(50, 51, 52), mag_ids=(53, 54, 55))
JOINT = ActionVocab("joint", end_id=2, joint_ids=(60, 61, 62, 63, 64, 65, 66))


def run_grammar(vocab: ActionVocab, max_free: int, rng: np.random.Generator, adversary: list[int]) -> list[int]:
    """Greedy 'generation' on random scores biased toward forbidden tokens, through the grammar."""
    prompt = torch.tensor([[7, 8, 9]])
    g = ActionGrammar(vocab, prompt.shape[1], n_rows=80, n_tokens=70, max_free=max_free, banned=[0, 1, 3])
    ids = prompt
    for _ in range(max_free + 3):
        scores = torch.tensor(rng.normal(size=(1, 80)), dtype=torch.float32)
        scores[0, adversary] += float(rng.uniform(0, 20))  # the raw model "wants" these
        nxt = g(ids, scores).argmax(-1, keepdim=True)
        ids = torch.cat([ids, nxt], 1)
        if int(nxt) == vocab.end_id:
            break
    return ids[0, prompt.shape[1] :].tolist()


@pytest.mark.parametrize("max_free", [0, 1, 5])
def test_the_grammar_always_ends_in_a_valid_action(max_free):
    rng = np.random.default_rng(max_free)
    adversaries = [[2], [53, 54, 55], [0, 1, 3], [75, 79], [51], list(range(80))]
    for trial in range(120):
        tail = run_grammar(VOCAB, max_free, rng, adversaries[trial % len(adversaries)])
        assert tail[-1] == VOCAB.end_id, tail
        action = VOCAB.action_from_ids(tail)
        first = next(i for i, t in enumerate(tail) if t in VOCAB.dir_ids)
        assert first <= max_free and all(t < 70 and t not in (0, 1, 3, 53, 54, 55) for t in tail[:first])
        expected_len = first + (2 if tail[first] == VOCAB.ok_id else 3)
        assert len(tail) == expected_len and action in ALL_ACTIONS


def test_the_joint_grammar_ends_in_one_joint_token():
    rng = np.random.default_rng(0)
    for trial in range(60):
        tail = run_grammar(JOINT, 4, rng, [[2], [0, 1], list(range(80))][trial % 3])
        assert tail[-1] == JOINT.end_id and sum(t in JOINT.joint_ids for t in tail) == 1
        assert JOINT.action_from_ids(tail) in ALL_ACTIONS


@pytest.fixture(scope="module")
def images(vlm_data, train_examples):
    examples, _ = train_examples
    return [render_example(e.row, vlm_data["crops"]) for e in examples[::5][:6]]


def test_the_model_always_decodes_a_valid_pair(stage1_dir, images):
    rt = VLMRuntime.load(stage1_dir, device="cpu")
    for use_cot in (True, False):
        res = rt.decode(images, use_cot=use_cot, max_cot_tokens=8, batch_size=4)
        assert len(res) == len(images) and all(r.valid and r.action in ALL_ACTIONS for r in res)
        assert all(r.text.splitlines()[-1].startswith("Action:") or use_cot for r in res)
        assert all(r.n_tokens <= (8 if use_cot else 0) + 2 for r in res)
        if not use_cot:
            assert all(rt.scheme.parse(r.text) == r.action for r in res)


def test_batched_left_padded_decoding_equals_one_by_one(stage2_dir, images):
    rt = VLMRuntime.load(stage2_dir, device="cpu")
    batched = rt.decode(images[:3], use_cot=True, max_cot_tokens=6, batch_size=3)
    single = [rt.decode([im], use_cot=True, max_cot_tokens=6, batch_size=1)[0] for im in images[:3]]
    assert [b.action for b in batched] == [s.action for s in single]
    assert [b.text for b in batched] == [s.text for s in single]


def test_joint_scheme_model_decodes(tiny_base, images):
    model, proc = load_vlm(tiny_base)
    scheme = get_scheme("joint")
    add_action_tokens(model, proc.tokenizer, scheme)
    res = decode_images(
        model.eval(),
        Encoder(proc, scheme, 102400),
        resolve_vocab(proc.tokenizer, scheme),
        images[:2],
        use_cot=True,
        max_cot_tokens=4,
    )
    assert all(r.valid and r.text.count("<act_") == 1 for r in res)

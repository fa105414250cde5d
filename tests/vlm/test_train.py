"""Stage 1 trains only the new rows (exactly), Stage 2 keeps the vision tower frozen, the path
learns (overfitting 8 samples), and a run resumes from its checkpoint."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from safetensors.torch import load_file

from refineany3d.config import VLMStage2Config
from refineany3d.vlm.builder import load_vlm
from refineany3d.vlm.tokens import add_action_tokens, get_scheme
from refineany3d.vlm.train import train_vlm_stage

EMB, HEAD = "model.language_model.embed_tokens.weight", "lm_head.weight"


def weights(folder) -> dict[str, torch.Tensor]:
    return load_file(folder / "model.safetensors")


def test_stage1_changes_only_the_new_rows_bit_exactly(stage1_dir, make_cfg):
    run = json.loads((stage1_dir / "run.json").read_text())
    cfg = make_cfg()
    assert run["spec"]["weight_decay"] > 0  # decay is on, and still no frozen row moves
    model, proc = load_vlm(stage1_dir / "base_tiny")
    info = add_action_tokens(model, proc.tokenizer, get_scheme("factored"), cfg.token_init, cfg.seed, cfg.anchor_word)
    before = {k: v.detach() for k, v in model.state_dict().items()}
    after = weights(stage1_dir)
    assert set(after) <= set(before) and len(after) == len(before)
    ids = torch.tensor(info["ids"])
    assert run["tokens"]["ids"] == info["ids"]
    for name, w in after.items():
        if name in (EMB, HEAD):
            frozen = torch.ones(w.shape[0], dtype=torch.bool)
            frozen[ids] = False
            assert torch.equal(w[frozen], before[name][frozen]), f"{name}: a frozen row changed"
            assert (w[ids] != before[name][ids]).any(1).all(), f"{name}: a new row did not train"
        else:
            assert torch.equal(w, before[name]), f"{name} changed in stage 1"
    assert run["parameters"]["trainable"] == 2 * 6 * 128  # the two 6 x hidden deltas
    assert run["label"].startswith("tiny random-init")
    assert run["recipe"] == "paper" and run["params"]["recipe"] == "paper"  # the test config's explicit stages
    assert run["recipes"]["from_scratch"]["stage2"]["unfreeze_vision"] and "paper" in run["recipes"]


def test_stage2_trains_the_llm_and_keeps_the_vision_tower_frozen(stage1_dir, stage2_dir):
    before, after = weights(stage1_dir), weights(stage2_dir)
    visual = [k for k in after if k.startswith("model.visual.")]
    assert any("merger" in k for k in visual) and any("deepstack" in k for k in visual)
    for name, w in after.items():
        if name.startswith("model.visual."):
            assert torch.equal(w, before[name]), f"{name} changed with the vision tower frozen"
        else:
            assert not torch.equal(w, before[name]), f"{name} did not train in stage 2"


def test_unfreeze_vision_ablation_trains_the_vision_tower(stage1_dir, vlm_data, train_examples, tmp_path, make_cfg):
    examples, counts = train_examples
    cfg = make_cfg(stage2=VLMStage2Config(lr=2e-3, max_steps=1, unfreeze_vision=True))
    train_vlm_stage(2, cfg, examples[:4], counts, vlm_data["crops"], tmp_path / "s2v", init_dir=stage1_dir)
    before, after = weights(stage1_dir), weights(tmp_path / "s2v")
    changed = [k for k in after if k.startswith("model.visual.") and not torch.equal(after[k], before[k])]
    assert any("patch_embed" in k for k in changed) and any("blocks.0" in k for k in changed)


def test_loss_falls_when_overfitting_8_samples(stage1_dir, vlm_data, train_examples, tmp_path, make_cfg):
    examples, counts = train_examples
    eight = examples[::4][:8]
    cfg = make_cfg(batch_size=8, stage2=VLMStage2Config(lr=3e-3, warmup=0.0, epochs=25, grad_clip=1.0))
    info = train_vlm_stage(2, cfg, eight, counts, vlm_data["crops"], tmp_path / "fit", init_dir=stage1_dir)
    losses = info["losses"]
    assert len(losses) == 25
    assert losses[-1] < 0.35 * losses[0], losses


def test_resume_from_a_checkpoint_gives_the_uninterrupted_result(
    stage1_dir, vlm_data, train_examples, tmp_path, make_cfg
):
    examples, counts = train_examples
    cfg = make_cfg(checkpoint_every=2, stage2=VLMStage2Config(lr=2e-3, max_steps=4))
    out = tmp_path / "s2"
    full = train_vlm_stage(2, cfg, examples[:16], counts, vlm_data["crops"], out, init_dir=stage1_dir, keep_state=True)
    state = json.loads((tmp_path / "s2.work" / "state.json").read_text())
    assert state["step"] == 2 and full["resumed_from_step"] == 0
    reference = weights(out)
    shutil.rmtree(out)  # as if the run had died after its step-2 checkpoint
    again = train_vlm_stage(2, cfg, examples[:16], counts, vlm_data["crops"], out, init_dir=stage1_dir)
    assert again["resumed_from_step"] == 2 and again["steps"] == 4
    assert again["losses"][:2] == full["losses"][:2]
    resumed = weights(out)
    for name, w in reference.items():
        torch.testing.assert_close(resumed[name], w, rtol=0, atol=1e-6, msg=name)
    assert not (tmp_path / "s2.work").exists()  # the state is removed once the run is complete


def test_plain_text_ablation_runs_end_to_end(vlm_data, tmp_path, make_cfg):
    """No new tokens: stage 1 has nothing to train (and says so), stage 2 and the export still work."""
    from refineany3d.vlm.data import load_examples
    from refineany3d.vlm.export import export_refiner

    cfg = make_cfg(token_scheme="plain", stage2=VLMStage2Config(lr=2e-3, max_steps=1))
    scheme = get_scheme("plain")
    examples, counts = load_examples(vlm_data["samples"], vlm_data["cot"], scheme, True)
    assert examples[0].answer.splitlines()[-1] in {scheme.action_line(a) for a in scheme.actions}
    s1 = train_vlm_stage(
        1, cfg, examples, counts, vlm_data["crops"], tmp_path / "s1", corpus=[e.answer for e in examples]
    )
    assert s1["steps"] == 0 and "nothing to train" in s1["skipped"]
    s2 = train_vlm_stage(2, cfg, examples[:4], counts, vlm_data["crops"], tmp_path / "s2", init_dir=tmp_path / "s1")
    assert s2["steps"] == 1
    res = export_refiner(tmp_path / "s2", tmp_path / "refiner", t_max=2, max_cot_tokens=4)
    assert res["contract"]["scheme"] == "plain" and res["contract"]["tokens"] == []
    with pytest.raises(ValueError, match="token scheme"):
        train_vlm_stage(
            2, make_cfg(), examples[:4], counts, vlm_data["crops"], tmp_path / "bad", init_dir=tmp_path / "s1"
        )


def test_gradient_checkpointing_gives_the_same_step(stage1_dir, vlm_data, train_examples, tmp_path, make_cfg):
    examples, counts = train_examples
    runs = {}
    for gc in (False, True):
        cfg = make_cfg(gradient_checkpointing=gc, stage2=VLMStage2Config(lr=2e-3, max_steps=2))
        runs[gc] = train_vlm_stage(
            2, cfg, examples[:8], counts, vlm_data["crops"], tmp_path / f"gc{gc}", init_dir=stage1_dir
        )
    assert runs[True]["gradient_checkpointing_active"] and not runs[False]["gradient_checkpointing_active"]
    assert runs[True]["losses"] == pytest.approx(runs[False]["losses"], rel=1e-5)
    a, b = weights(tmp_path / "gcFalse"), weights(tmp_path / "gcTrue")
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=1e-4, atol=1e-6, msg=name)
    assert json.loads((tmp_path / "gcTrue" / "config.json").read_text())["text_config"].get("use_cache", True)


def test_stage2_order_depends_on_the_config_seed_not_on_torchs_global_seed(
    stage1_dir, vlm_data, train_examples, tmp_path, make_cfg
):
    """A Stage-2 process builds no tiny model, so nothing seeds torch globally: the same config must
    train the same model whatever torch's global seed is (it did not: accelerate's sampler read it)."""
    examples, counts = train_examples
    cfg = make_cfg(batch_size=2, stage2=VLMStage2Config(lr=2e-3, max_steps=3, warmup=0.0))
    runs = []
    for global_seed in (1, 2):
        torch.manual_seed(global_seed)  # what a fresh process has: some seed of its own
        out = tmp_path / f"g{global_seed}"
        runs.append(train_vlm_stage(2, cfg, examples[:16], counts, vlm_data["crops"], out, init_dir=stage1_dir))
    assert runs[0]["losses"] == runs[1]["losses"]
    a, b = weights(tmp_path / "g1"), weights(tmp_path / "g2")
    assert all(torch.equal(a[k], b[k]) for k in a)
    torch.manual_seed(1)
    other = train_vlm_stage(
        2,
        make_cfg(batch_size=2, seed=1, stage2=cfg.stage2),
        examples[:16],
        counts,
        vlm_data["crops"],
        tmp_path / "s1",
        init_dir=stage1_dir,
    )
    assert other["losses"][0] != runs[0]["losses"][0]  # the config's seed does choose the order

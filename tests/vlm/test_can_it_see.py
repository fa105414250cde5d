"""Can the VLM path see? The tiny random-init Qwen3-VL, trained through the project's own path
(Stage 1 and Stage 2 of refineany3d.vlm.train: the Encoder's prompt and label mask, the collator,
accelerate) on a purely visual rule rendered by the project's render function (the wireframe
smaller than the object's silhouette -> <depth_closer>, larger -> <depth_farther>; fixtures.
write_sight_fixture), then decoded through the inference path (VLMRuntime: constrained decoding
of the action tokens), must get >= 95 % of held-out objects right, and must be at chance when
the images are blanked. A bug that keeps image tokens from the LM, shifts the label mask or
decodes with another prompt than it trained on fails here, before anyone spends GPU-days.

The recipe is the pipeline's own from-scratch one (vlm.recipe auto on the tiny model:
config.VLMRecipeConfig), only shortened to 400 steps of 8 and so trained at the short budgets'
lr 3e-4 (the ablation's too; the full recipe's 1e-4 is for its 2 epochs): vision tower trained
(1e-3 and 2e-3 stayed at chance for 800 steps on this rule; the paper's 1e-5 is for a pretrained
8B), 128 x 128 input. About 2 minutes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from refineany3d.config import VLMConfig, VLMRecipeConfig
from refineany3d.vlm.data import load_examples, render_example
from refineany3d.vlm.fixtures import write_sight_fixture
from refineany3d.vlm.tokens import get_scheme

STEPS = 400
SHORT_LR = 3e-4  # a 400-step budget needs more than the full recipe's lr


@pytest.fixture(scope="module")
def seeing(tmp_path_factory) -> dict:
    from refineany3d.vlm.runtime import VLMRuntime
    from refineany3d.vlm.train import train_vlm_stage

    root = tmp_path_factory.mktemp("can_it_see")
    paths = write_sight_fixture(root / "data", n_train=320, n_test=40, seed=0)
    scheme = get_scheme("factored")
    train, counts = load_examples(paths["samples"], None, scheme, False, split="train")
    test, _ = load_examples(paths["samples"], None, scheme, False, split="test")
    recipe = VLMRecipeConfig()  # the default from-scratch recipe, with a step budget for CI
    recipe = replace(
        recipe,
        stage1=replace(recipe.stage1, subsample=1.0, max_steps=1),
        stage2=replace(recipe.stage2, epochs=100.0, max_steps=STEPS, lr=SHORT_LR),
    )
    cfg = VLMConfig(use_cot=False, infer_use_cot=False, batch_size=8, decode_batch_size=20, from_scratch=recipe)
    s1 = train_vlm_stage(1, cfg, train, counts, paths["crops"], root / "s1", corpus=[e.answer for e in train])
    s2 = train_vlm_stage(2, cfg, train, counts, paths["crops"], root / "s2", init_dir=root / "s1")
    rt = VLMRuntime.load(root / "s2")
    images = [render_example(e.row, paths["crops"]) for e in test]
    return {"rt": rt, "test": test, "images": images, "s1": s1, "s2": s2}


def direction_accuracy(rt, images, examples) -> float:
    res = rt.decode(images, use_cot=False)
    assert all(r.valid for r in res)  # the grammar always yields an action
    return float(np.mean([r.action.direction == e.action.direction for r, e in zip(res, examples)]))


def test_the_rule_is_balanced_and_the_model_trained_as_asked(seeing):
    dirs = [e.action.direction for e in seeing["test"]]
    assert len(set(dirs)) == 2 and abs(np.mean([int(d) for d in dirs])) < 0.2  # two classes, half each
    s2 = seeing["s2"]
    assert s2["steps"] == STEPS and s2["image_side"] == 128
    assert s2["recipe"] == "from_scratch" and s2["spec"]["unfreeze_vision"] and s2["spec"]["lr"] == SHORT_LR
    assert set(s2["recipes"]) == {"paper", "from_scratch"}  # both recipes are written into the run folder
    assert s2["losses"][-1] < 0.25 * s2["losses"][0]


def test_the_tiny_vlm_learns_a_purely_visual_rule(seeing):
    acc = direction_accuracy(seeing["rt"], seeing["images"], seeing["test"])
    print(f"can it see: held-out direction accuracy {acc:.3f} (n {len(seeing['test'])})")
    assert acc >= 0.95, f"held-out direction accuracy {acc:.3f} < 0.95: does the image reach the LM?"


def test_without_the_image_it_is_at_chance(seeing):
    blank = [np.zeros_like(im) for im in seeing["images"]]
    acc = direction_accuracy(seeing["rt"], blank, seeing["test"])
    print(f"can it see: blanked images, direction accuracy {acc:.3f}")
    assert 0.3 <= acc <= 0.7, f"blanked images gave accuracy {acc:.3f}: the answer does not come from the picture"

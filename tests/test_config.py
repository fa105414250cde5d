"""params.yaml loads into the config dataclasses, and every dvc.yaml params key exists there."""

from pathlib import Path

import pytest
import yaml

from refineany3d.config import KittiConfig, Params

REPO = Path(__file__).resolve().parents[1]


def test_params_yaml_loads_into_dataclasses():
    params = Params.from_yaml(REPO / "params.yaml")
    assert params.kitti.cam_offset in ("p2", "none")


def dvc_param_keys() -> list[tuple[str, str]]:
    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())
    keys = []
    for name, stage in dvc["stages"].items():
        for entry in stage.get("params", []):
            for key in entry if isinstance(entry, dict) else [entry]:
                keys.append((name, key))
    return keys


@pytest.mark.parametrize("stage, key", dvc_param_keys())
def test_every_dvc_params_key_exists_in_config(stage, key):
    obj = Params.from_yaml(REPO / "params.yaml")
    for part in key.split("."):
        assert hasattr(obj, part), f"dvc.yaml stage {stage}: params key {key!r} is not in refineany3d.config"
        obj = getattr(obj, part)


def test_every_stage_lists_its_own_script():
    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())
    for name, stage in dvc["stages"].items():
        module = stage["cmd"].split("-m ")[1].split()[0]
        assert module.replace(".", "/") + ".py" in stage["deps"], name


def test_unknown_and_invalid_keys_are_errors():
    with pytest.raises(ValueError, match="unknown keys"):
        Params.from_dict({"kitti": {"cam_ofset": "p2"}})
    with pytest.raises(ValueError, match="unknown keys"):
        Params.from_dict({"nonsense": {}})
    with pytest.raises(ValueError, match="cam_offset"):
        KittiConfig(cam_offset="p3")


# ---------------------------------------------------------------- the smoke profile (params_smoke.yaml)


def smoke_params():
    from flows.smoke import profile_params

    return Params.from_dict(profile_params(REPO / "params.yaml", REPO / "params_smoke.yaml"))


def test_smoke_profile_overlays_params_yaml_and_loads_into_dataclasses():
    smoke = smoke_params()
    assert smoke.data.preset == "tiny"
    vlm = smoke.vlm.resolved()  # the tiny model trains with the from-scratch recipe
    assert vlm.recipe == "from_scratch" and vlm.stage1.max_steps > 0 and vlm.stage2.max_steps > 0


@pytest.mark.parametrize("stage, key", dvc_param_keys())
def test_every_dvc_params_key_exists_in_the_smoke_profile(stage, key):
    obj = smoke_params()
    for part in key.split("."):
        assert hasattr(obj, part), f"dvc.yaml stage {stage}: params key {key!r} missing with params_smoke.yaml"
        obj = getattr(obj, part)


# ---------------------------------------------------------------- the VLM recipe (issue 14)


def test_the_tiny_model_resolves_to_the_from_scratch_recipe_and_a_checkpoint_to_the_papers():
    from refineany3d.config import VLMConfig

    tiny = VLMConfig().resolved()
    assert tiny.recipe == "from_scratch"
    assert (tiny.stage2.lr, tiny.stage2.unfreeze_vision, tiny.max_pixels) == (1e-4, True, 128 * 128)
    paper = VLMConfig(model="checkpoints/Qwen3-VL-8B-Instruct").resolved()
    assert paper.recipe == "paper"
    assert (paper.stage2.lr, paper.stage2.unfreeze_vision, paper.max_pixels) == (1e-5, False, 102400)
    forced = VLMConfig(recipe="paper").resolved()  # the paper's recipe on the tiny model (the ablation)
    assert forced.stage2.lr == 1e-5 and forced.resolved() == forced


def test_a_cot_share_outside_0_1_is_an_error():
    from refineany3d.config import VLMStage2Config

    with pytest.raises(ValueError, match="cot_share"):
        VLMStage2Config(cot_share=1.5)


def test_an_unknown_vlm_recipe_is_an_error():
    from refineany3d.config import VLMConfig

    with pytest.raises(ValueError, match="vlm.recipe"):
        VLMConfig(recipe="scratch")


def test_gain_head_plans_are_the_refiners_own_and_checked():
    from refineany3d.config import GAIN_HEAD_PLANS, GainHeadConfig
    from refineany3d.refine.gainhead import PLANS

    assert GAIN_HEAD_PLANS == PLANS
    assert GainHeadConfig(plans=["fused", "row"]).plans == ["fused", "row"]
    for bad in (["lidar"], ["fused", "fused"]):
        with pytest.raises(ValueError, match="gain_head.plans"):
            GainHeadConfig(plans=bad)


def test_visual_head_plans_are_the_gain_heads_and_checked():
    from refineany3d.config import VisualHeadConfig

    assert VisualHeadConfig().plans == [] and VisualHeadConfig(plans=["row"]).plans == ["row"]
    for bad in (["lidar"], ["row", "row"]):
        with pytest.raises(ValueError, match="visual_head.plans"):
            VisualHeadConfig(plans=bad)

"""Export a trained VLM as a servable HF folder (stage `export_vlm`; outs models/refiner/).

    config.json, model.safetensors    the weights (bf16 for a real checkpoint, fp32 for the tiny one)
    tokenizer.json, tokenizer_config  the tokenizer with the action tokens as single special tokens
    processor_config.json             image sizing that leaves the rendered side x side picture unchanged
    chat_template.jinja
    generation_config.json            greedy, eos = <|im_end|> (end of turn), pad id
    action_tokens.json                the contract: token ids, meanings, direction signs, alpha values,
                                      T_max, grammar, prompt, image side, whether it is the tiny model
    run.json                          provenance (training run.json + export settings, git SHA)

`vllm serve models/refiner --port 8000` serves it as is (the `vllm` backend's server). After
writing, the folder is reloaded offline and one picture is decoded with the constrained decoder
as a self-check (token ids match the contract, the answer is a valid action). The folder is
assembled next to the output and swapped into place.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import torch

from ..actions import STEP_ALPHA, Direction
from ..io.atomic import atomic_write_json
from . import TINY_MODEL_LABEL
from .builder import is_tiny, load_vlm, set_generation_ids
from .prompt import NO_COT_PREFILL, configure_image_processor, image_side, patch_factor, prompt_text
from .runinfo import read_run_info, write_run_info
from .runtime import CONTRACT_FILE, VLMRuntime
from .tokens import END_OF_TURN, MEANINGS, TokenScheme, get_scheme, joint_token, resolve_vocab
from .train import swap_into

GRAMMARS = {
    "factored": "TEXT* DIR (MAG)? END  (MAG only after <depth_closer>/<depth_farther>)",
    "joint": "TEXT* JOINT END",
    "plain": "TEXT* 'Action: ' <plain words> END (parsed, not constrained)",
}


def token_entries(scheme: TokenScheme, tokenizer) -> list[dict]:
    """One contract row per new token: id, group, meaning, direction sign, alpha."""
    from ..actions import ALL_ACTIONS

    rows = []
    if scheme.name == "factored":
        for d in (Direction.CLOSER, Direction.OK, Direction.FARTHER):
            rows.append({"token": d.token, "group": "direction", "direction": int(d), "meaning": MEANINGS[d.token]})
        for k, tok in enumerate(("<step_small>", "<step_medium>", "<step_large>")):
            rows.append({"token": tok, "group": "magnitude", "alpha": STEP_ALPHA[k], "meaning": MEANINGS[tok]})
    elif scheme.name == "joint":
        for a in ALL_ACTIONS:
            rows.append(
                {
                    "token": joint_token(a),
                    "group": "joint",
                    "direction": int(a.direction),
                    "alpha": a.magnitude.alpha,
                    "meaning": f"{a.tokens} as one token",
                }
            )
    for r in rows:
        r["id"] = int(tokenizer.convert_tokens_to_ids(r["token"]))
    return rows


def action_contract(
    scheme: TokenScheme, tokenizer, t_max: int, side: int, max_pixels: int, run: dict, max_cot_tokens: int
) -> dict:
    params = run.get("params", {})
    label = run.get("label", "")
    return {
        "scheme": scheme.name,
        "tokens": token_entries(scheme, tokenizer),
        "end_of_turn": {"token": END_OF_TURN, "id": int(tokenizer.convert_tokens_to_ids(END_OF_TURN))},
        "step_alpha": {"small": STEP_ALPHA[0], "medium": STEP_ALPHA[1], "large": STEP_ALPHA[2]},
        "depth_update": "d' = d + dir * alpha * s_obj, s_obj = (w + h + l) / 3, along the camera ray",
        "t_max": int(t_max),
        "grammar": GRAMMARS[scheme.name],
        "instruction": scheme.instruction,
        "no_cot_prefill": NO_COT_PREFILL,
        "image_side": side,
        "max_pixels": max_pixels,
        "trained_with_cot": trained_with_cot(params),
        "max_cot_tokens": int(max_cot_tokens),
        "label": label,
        "tiny_model": bool(label),
    }


def trained_with_cot(params: dict) -> bool:
    """Whether Stage 2 showed the model any CoT: use_cot and a Stage 2 cot_share above 0 (the tiny
    from-scratch recipe trains the bare Action line only)."""
    from ..config import cot_trained

    return cot_trained(params.get("use_cot", True), float((params.get("stage2") or {}).get("cot_share", 1.0)))


def export_refiner(
    model_dir: str | Path,
    out_dir: str | Path,
    t_max: int,
    dtype: str = "auto",
    max_cot_tokens: int = 160,
    infer_use_cot: bool = True,
) -> dict:
    """Write the servable folder from a stage-2 folder; returns the contract + self-check.

    `max_cot_tokens` is the free-text budget written into the contract and generation config."""
    src, out = Path(model_dir), Path(out_dir)
    run = read_run_info(src)
    scheme = get_scheme(run.get("scheme", "factored"))
    tiny = bool(run.get("label")) or is_tiny(src) or (src / "base_tiny").is_dir()
    if tiny and not run.get("label"):
        run["label"] = TINY_MODEL_LABEL
    save_dtype = (torch.float32 if tiny else torch.bfloat16) if dtype == "auto" else getattr(torch, dtype)
    model, processor = load_vlm(src, dtype="float32", device="cpu", attn="sdpa")
    resolve_vocab(processor.tokenizer, scheme)  # fails unless every token is a single id
    max_pixels = int(run.get("params", {}).get("max_pixels", 102400))
    side = image_side(max_pixels, 336, patch_factor(processor))
    configure_image_processor(processor, side)
    set_generation_ids(model, processor.tokenizer)
    model.generation_config.max_new_tokens = int(max_cot_tokens) + 3
    contract = action_contract(scheme, processor.tokenizer, t_max, side, max_pixels, run, max_cot_tokens)
    contract["infer_use_cot"] = bool(infer_use_cot) and contract["trained_with_cot"]  # never a CoT it never saw
    work = out.with_name(out.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)
    model.to(save_dtype).save_pretrained(work, safe_serialization=True)
    processor.save_pretrained(work)
    atomic_write_json(work / CONTRACT_FILE, contract, indent=1)
    write_run_info(
        work,
        {
            **run,
            "exported_from": str(src),
            "export_dtype": str(save_dtype).replace("torch.", ""),
            "prompt_template": prompt_text(processor, scheme.instruction),
        },
    )
    check = self_check(work, contract)
    swap_into(work, out)
    print(
        f"export_vlm: {src} -> {out} ({scheme.name}, {len(contract['tokens'])} action tokens, "
        f"{check['weights_mb']:.1f} MB, self-check {check['answer']!r})" + (f"  [{run['label']}]" if tiny else "")
    )
    return {"contract": contract, "self_check": check}


def self_check(folder: Path, contract: dict) -> dict:
    """Reload offline, compare ids with the contract, decode one picture under the grammar."""
    rt = VLMRuntime.load(folder, device="cpu", dtype="float32")
    for row in contract["tokens"]:
        ids = rt.processor.tokenizer.encode(row["token"], add_special_tokens=False)
        if ids != [row["id"]]:
            raise RuntimeError(f"{folder}: {row['token']} reloads as {ids}, contract says [{row['id']}]")
    img = np.full((336, 336, 3), 96, np.uint8)
    res = rt.decode([img], use_cot=False)[0]
    if not res.valid and contract["scheme"] != "plain":  # plain text is parsed, not constrained
        raise RuntimeError(f"{folder}: the self-check answer {res.text!r} is not a valid action")
    size = sum(p.stat().st_size for p in folder.glob("*.safetensors")) / 2**20
    return {"answer": res.text, "action": res.action.tokens, "valid": res.valid, "weights_mb": size}

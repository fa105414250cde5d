"""Training examples: samples.parquet + cot.parquet -> rendered image + fixed prompt -> masked labels.

An example is one perturbed sample: the picture is re-rendered from its stored crop with the
shared render function (`refineany3d.curation.perturb.render_row` -> `render.render_sample`),
resized explicitly to the processor's side (vlm.prompt), and put in the scheme's fixed
instruction prompt. The answer is the CoT prose + "\\n" + the scheme's Action line (or only the
Action line for the "No CoT" ablation) + the end-of-turn token. Prompt and answer are tokenized
separately and concatenated, so the label mask is exact for any chat template: every prompt
position (image tokens included) is -100, the whole answer (prose, action tokens, end-of-turn)
is supervised. The model's loss shifts the labels itself.

Every sample of the split ends in one place: an example, or a counted exclusion (no CoT row:
rejected upstream by the cot stage). A CoT whose Action line disagrees with the sample's target
is a DataError naming the sample.
"""

from __future__ import annotations

import zlib
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from ..actions import Action, Direction, Magnitude, action_line
from ..errors import DataError
from .prompt import check_grid, configure_image_processor, image_side, patch_factor, prepare_image, prompt_text
from .tokens import END_OF_TURN, TokenScheme

SAMPLE_COLUMNS = (
    "sample_id",
    "target_direction",
    "target_magnitude",
    "crop_path",
    "crop_x0",
    "crop_y0",
    "crop_scale",
    "crop_size",
    "K",
    "center_cam",
    "dimensions",
    "R_cam",
    "split",
)


@dataclass(frozen=True)
class VLMExample:
    """One training/eval sample: its samples.parquet row (for rendering), target action and answer."""

    sample_id: str
    row: dict
    action: Action
    answer: str


def read_table(path: str | Path, columns: Sequence[str]) -> list[dict]:
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "file not found")
    names = pq.read_schema(path).names
    missing = [c for c in columns if c not in names]
    if missing:
        raise DataError(path, "schema", f"missing columns {missing}")
    return pq.read_table(path).to_pylist()


def row_action(row: dict, where: str) -> Action:
    try:
        return Action(Direction(int(row["target_direction"])), Magnitude(int(row["target_magnitude"])))
    except ValueError as exc:
        raise DataError(where, row.get("sample_id"), f"invalid target: {exc}") from None


def load_examples(
    samples_path: str | Path,
    cot_path: str | Path | None,
    scheme: TokenScheme,
    use_cot: bool,
    split: str | None = "train",
    cot_share: float = 1.0,
    seed: int = 0,
) -> tuple[list[VLMExample], dict]:
    """The split's examples and the counts {samples, examples, without_cot[, cot_share, action_only]}, sorted
    by sample_id; action_only = the examples answered with the bare Action line.

    With use_cot, `cot_share` < 1 trains only that share of the samples on their CoT (a fixed draw per
    (seed, sample_id), `takes_cot`); the others answer with the bare Action line, the no-CoT answer."""
    rows = [r for r in read_table(samples_path, SAMPLE_COLUMNS) if split is None or r["split"] == split]
    cots = {}
    if use_cot:
        if cot_path is None:
            raise ValueError("use_cot needs cot.parquet")
        cots = {c["sample_id"]: c for c in read_table(cot_path, ("sample_id", "cot_text", "action_line"))}
    examples, without, bare = [], 0, 0
    for row in sorted(rows, key=lambda r: r["sample_id"]):
        action = row_action(row, str(samples_path))
        if not use_cot or not takes_cot(row["sample_id"], cot_share, seed):
            examples.append(VLMExample(row["sample_id"], row, action, scheme.action_line(action)))
            bare += 1
            continue
        cot = cots.get(row["sample_id"])
        if cot is None:
            without += 1
            continue
        if cot["action_line"].strip() != action_line(action):
            raise DataError(
                cot_path,
                row["sample_id"],
                f"CoT action line {cot['action_line']!r} != target " f"{action_line(action)!r}",
            )
        answer = cot["cot_text"].strip() + "\n" + scheme.action_line(action)
        examples.append(VLMExample(row["sample_id"], row, action, answer))
    counts = {"split": split, "samples": len(rows), "examples": len(examples), "without_cot": without}
    if use_cot and cot_share < 1.0:
        counts["cot_share"] = cot_share
    if bare:
        counts["action_only"] = bare  # examples answered with the bare Action line
    return examples, counts


def takes_cot(sample_id: str, cot_share: float, seed: int) -> bool:
    """Whether this sample trains on its CoT: a uniform draw in [0, 1) fixed by (seed, sample_id) is below
    cot_share, so the same samples keep their CoT in every epoch, process and run."""
    if cot_share >= 1.0:
        return True
    draw = zlib.crc32(f"{seed}:{sample_id}".encode()) / 2**32
    return draw < cot_share


def stratified_subsample(examples: Sequence[VLMExample], fraction: float, seed: int) -> list[VLMExample]:
    """round(fraction x n) examples per target action (at least 1 per non-empty stratum), seeded."""
    if fraction >= 1.0:
        return list(examples)
    rng = np.random.default_rng(seed)
    strata: dict[int, list[VLMExample]] = defaultdict(list)
    for ex in examples:
        strata[ex.action.index].append(ex)
    kept = []
    for key in sorted(strata):
        group = strata[key]
        n = max(1, int(round(fraction * len(group))))
        kept.extend(group[i] for i in sorted(rng.choice(len(group), size=n, replace=False)))
    return sorted(kept, key=lambda e: e.sample_id)


class Encoder:
    """Turns (picture, answer) into model inputs for one processor + scheme; no silent resize."""

    def __init__(self, processor, scheme: TokenScheme, max_pixels: int, crop_size: int = 336) -> None:
        self.processor, self.scheme = processor, scheme
        self.patch = int(processor.image_processor.patch_size)
        self.side = image_side(max_pixels, crop_size, patch_factor(processor))
        configure_image_processor(processor, self.side)
        self.end_ids = processor.tokenizer(END_OF_TURN, add_special_tokens=False)["input_ids"]

    def encode_prompt(self, image: np.ndarray, prefill: str = "", text: str | None = None) -> dict:
        """input_ids (T,), attention_mask, mm_token_type_ids (T,), pixel_values (P, D), image_grid_thw (1, 3).

        `text` overrides the scheme's templated prompt (the serving path passes a request's own)."""
        text = prompt_text(self.processor, self.scheme.instruction, prefill) if text is None else text
        enc = self.processor(text=[text], images=[prepare_image(image, self.side)], return_tensors="pt")
        check_grid(enc["image_grid_thw"], self.side, self.patch)
        out = {k: enc[k][0] for k in ("input_ids", "attention_mask")}
        out["mm_token_type_ids"] = (
            enc["mm_token_type_ids"][0]
            if "mm_token_type_ids" in enc
            else (enc["input_ids"][0] == self.processor.tokenizer.convert_tokens_to_ids("<|image_pad|>")).long()
        )
        out["pixel_values"], out["image_grid_thw"] = enc["pixel_values"], enc["image_grid_thw"]
        return out

    def encode_train(self, image: np.ndarray, answer: str) -> dict:
        """encode_prompt + the answer and end-of-turn; labels -100 over the prompt."""
        enc = self.encode_prompt(image)
        ans = torch.tensor(self.processor.tokenizer(answer, add_special_tokens=False)["input_ids"] + self.end_ids)
        n = len(enc["input_ids"])
        enc["input_ids"] = torch.cat([enc["input_ids"], ans])
        enc["attention_mask"] = torch.ones(len(enc["input_ids"]), dtype=torch.long)
        enc["mm_token_type_ids"] = torch.cat([enc["mm_token_type_ids"], torch.zeros(len(ans), dtype=torch.long)])
        enc["labels"] = torch.cat([torch.full((n,), -100), ans])
        return enc


def render_example(row: dict, crops_dir: str | Path) -> np.ndarray:
    """The sample's picture via the shared render path (curation.perturb.render_row)."""
    from ..curation.perturb import render_row

    try:
        return render_row(row, crops_dir)
    except DataError as exc:
        raise DataError(exc.path, f"sample {row['sample_id']}", exc.reason) from None


class VLMDataset(torch.utils.data.Dataset):
    """Examples rendered and encoded on access (crops decoded per item: < 1 ms)."""

    def __init__(self, examples: Sequence[VLMExample], crops_dir: str | Path, encoder: Encoder) -> None:
        self.examples, self.crops_dir, self.encoder = list(examples), Path(crops_dir), encoder

    def __len__(self) -> int:
        return len(self.examples)

    def __getitem__(self, i: int) -> dict:
        ex = self.examples[i]
        return self.encoder.encode_train(render_example(ex.row, self.crops_dir), ex.answer)


def collate(items: Sequence[dict], pad_id: int, padding_side: str = "right") -> dict:
    """Pad the token tensors (labels with -100, mm types with 0), concatenate the image tensors."""
    width = max(len(it["input_ids"]) for it in items)
    out: dict[str, torch.Tensor] = {}
    fills = {"input_ids": pad_id, "attention_mask": 0, "mm_token_type_ids": 0, "labels": -100}
    for key, fill in fills.items():
        if key not in items[0]:
            continue
        rows = []
        for it in items:
            pad = torch.full((width - len(it[key]),), fill, dtype=it[key].dtype)
            rows.append(torch.cat([pad, it[key]] if padding_side == "left" else [it[key], pad]))
        out[key] = torch.stack(rows)  # (B, T)
    out["pixel_values"] = torch.cat([it["pixel_values"] for it in items])  # (sum P, D)
    out["image_grid_thw"] = torch.cat([it["image_grid_thw"] for it in items])  # (B, 3)
    return out

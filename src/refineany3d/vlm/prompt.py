"""The fixed instruction, the chat messages, and image sizing without silent resizes.

Qwen3-VL's image processor resizes every image to a multiple of patch x merge = 32 pixels
(smart_resize) within [min_pixels, max_pixels]: a 336 x 336 crop silently becomes 320 x 320.
Here the rendered crop is resized *explicitly* (cv2.INTER_AREA) to `image_side(max_pixels)`, the
processor's pixel bounds are set so that this side passes unchanged, and `check_grid` fails if
the processor resized anyway. The same sizing is used in training, local decoding and the
vLLM client (which sends the already-sized image).

The prompt is the scheme's fixed instruction in one user turn with the image first; the
assistant answer is CoT prose + "\\n" + the Action line. Skipping the CoT at inference prefills
the assistant turn with NO_COT_PREFILL ("Action: "), exactly the tokens that precede the
action in every training target.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

NO_COT_PREFILL = "Action: "


def patch_factor(processor) -> int:
    """Side granularity of the processor: patch_size x merge_size (32 for Qwen3-VL)."""
    ip = processor.image_processor
    return int(ip.patch_size) * int(ip.merge_size)


def image_side(max_pixels: int, crop_size: int = 336, factor: int = 32) -> int:
    """The largest multiple of `factor` <= crop_size whose square fits in max_pixels."""
    side = min(int(crop_size), math.isqrt(int(max_pixels)))
    side = side // factor * factor
    if side < factor:
        raise ValueError(f"max_pixels {max_pixels} is below one {factor}x{factor} merged patch")
    return side


def configure_image_processor(processor, side: int) -> None:
    """Pixel bounds that leave a side x side image unchanged (no silent resize)."""
    factor = patch_factor(processor)
    if side % factor:
        raise ValueError(f"image side {side} is not a multiple of the processor's {factor}")
    processor.image_processor.size = {"shortest_edge": side * side, "longest_edge": side * side}
    for name in ("min_pixels", "max_pixels"):
        if hasattr(processor.image_processor, name):
            setattr(processor.image_processor, name, side * side)


def prepare_image(image: np.ndarray, side: int) -> np.ndarray:
    """(S, S, 3) RGB uint8 -> (side, side, 3), resized here (area filter) when S != side."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an RGB uint8 (H, W, 3) image, got {image.dtype} {image.shape}")
    if image.shape[:2] == (side, side):
        return image
    interp = cv2.INTER_AREA if image.shape[0] > side else cv2.INTER_LINEAR
    return cv2.resize(image, (side, side), interpolation=interp)


def messages(instruction: str, prefill: str = "") -> list[dict]:
    """One user turn (image, then the instruction); an assistant turn when prefilling."""
    msgs = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": instruction}]}]
    if prefill:
        msgs.append({"role": "assistant", "content": [{"type": "text", "text": prefill}]})
    return msgs


def prompt_text(processor, instruction: str, prefill: str = "") -> str:
    """The chat-templated prompt ending where the model starts (or continues) its answer."""
    text = processor.apply_chat_template(messages(instruction), tokenize=False, add_generation_prompt=True)
    return text + prefill


def check_grid(image_grid_thw, side: int, patch: int) -> None:
    """Raise when the processor resized the image (grid in patch units must equal side/patch)."""
    grid = np.asarray(image_grid_thw).reshape(-1, 3)
    want = side // patch
    bad = grid[(grid[:, 1] != want) | (grid[:, 2] != want)]
    if len(bad):
        raise RuntimeError(
            f"the image processor resized a {side}x{side} image to grid {bad[0].tolist()} "
            f"(expected {want}x{want} patches): pixel bounds not configured"
        )

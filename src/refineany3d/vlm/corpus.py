"""The tiny tokenizer's training corpus, generated locally (no download).

The tiny random Qwen3-VL needs a tokenizer; its BPE merges are learned here from sentences the
project itself produces: the four-step CoT structure of the paper (identify / recall / evidence /
decision, size and enclosure cues) over the Omni3D category names, the instruction prompts of
every token scheme, the token-init phrases, and the actual CoT targets of the training set when
the caller passes them (`extra`). Deterministic for a given seed and input, so a rebuilt tiny
model has the same vocabulary.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..categories import OMNI3D_50_NAMES

VIEWS = (
    "viewed from behind",
    "viewed from the front",
    "seen from the side",
    "viewed slightly from above",
    "seen at an angle",
    "partly in shadow",
    "on a street",
    "in a room",
    "near a wall",
    "on the floor",
)
COLOURS = ("black", "white", "red", "blue", "grey", "brown", "green", "silver", "dark", "light")
SIZE_CUES = (
    "The wireframe is noticeably smaller than the {c}'s outline.",
    "The wireframe is clearly larger than the {c} itself.",
    "The projected box is slightly smaller than the {c}.",
    "The projected box looks a little too large for the {c}.",
    "The wireframe matches the size of the {c} well.",
)
ENCLOSURE_CUES = (
    "The {c}'s near surface protrudes in front of the wireframe's near face.",
    "The wireframe encloses the {c} loosely, leaving empty volume around it.",
    "Parts of the {c} stick out past the edges of the box.",
    "The box wraps the {c} tightly on every side.",
    "There is a gap between the {c} and the wireframe's faces.",
)
DECISIONS = (
    "This indicates the box is too far from the camera, requiring a closer correction by a {m} step.",
    "This indicates the box is too close to the camera, requiring a farther correction by a {m} step.",
    "This indicates the depth is already right, so no depth correction is needed.",
    "The box should move {d} by a {m} step.",
)
RECALL = (
    "{C}s typically span around {a} to {b} centimetres.",
    "A typical {c} is about {a} cm wide and {b} cm tall.",
    "{C}s are usually between {a} and {b} cm long.",
)
GENERIC = (
    "The camera looks at the scene and the object sits in the middle of the crop.",
    "Depth is the distance of the object's centre along the camera's optical axis.",
    "Moving the box along its camera ray keeps its image location but changes its size.",
    "A box that is too far appears smaller than the object; too close, larger.",
    "Reason step by step, then give the answer on the last line.",
    "Each step is relative to the object's own size, the mean of its width, height and length.",
    "The number of steps is small: one or two are usually enough.",
    "Images, boxes, cameras and objects of many categories, indoors and outdoors.",
)


def tokenizer_corpus(extra: Iterable[str] = (), n_objects: int = 400, seed: int = 0) -> list[str]:
    """Sentences for BPE training: templated CoT-style prose + scheme prompts + `extra` texts."""
    from .tokens import SCHEMES  # local import: tokens imports nothing from here

    rng = np.random.default_rng(seed)
    lines = list(GENERIC)
    for scheme in SCHEMES.values():
        lines.append(scheme.instruction)
        lines.extend(scheme.phrases.values())
        lines.extend(scheme.action_text(a) for a in scheme.actions)
    for _ in range(n_objects):
        lines.append(cot_like_sentence(rng))
    lines.extend(str(t) for t in extra if t)
    return lines


def cot_like_sentence(rng: np.random.Generator) -> str:
    """One identify / recall / evidence / decision paragraph for a random category."""
    c = str(rng.choice(OMNI3D_50_NAMES))
    parts = [f"A {rng.choice(COLOURS)} {c} {rng.choice(VIEWS)}."]
    if rng.random() < 0.7:
        a = int(rng.integers(10, 200))
        parts.append(str(rng.choice(RECALL)).format(c=c, C=c.capitalize(), a=a, b=a + int(rng.integers(5, 100))))
    cues = [SIZE_CUES, ENCLOSURE_CUES][int(rng.integers(2))]
    parts.append(str(rng.choice(cues)).format(c=c))
    parts.append(
        str(rng.choice(DECISIONS)).format(
            m=rng.choice(("small", "medium", "large")), d=rng.choice(("closer", "farther"))
        )
    )
    return " ".join(parts)

"""The semantic judge's contract: the structured judgment, the prompt, the keep rule, the interface.

Paper App. "Data Curation Details" -> "VLM-based semantic filter": for every annotation that
survived the geometric filter, a VLM looks at a 336 x 336 crop around the object (1.5x margin,
the 2D box drawn in red) and returns whether the object is recognizable, its category from a
closed set, agreement with the claimed category, occlusion severity, image-edge truncation, box
tightness and image quality. An annotation is kept when the object is recognizable, the
categories are not in clear conflict, and none of occlusion / truncation / tightness / quality
is rated in its worst level (`keep_decision`).

The paper does not publish its prompt, its level names or its 54 class names; the choices here
are ours and are recorded (with a hash) in every run description:
  * levels: three ordinal levels per graded field, the last one is the worst (LEVELS);
  * closed set: Omni3D's 50 evaluation classes + "tram", "monitor", "potted plant" (frequent
    Omni3D/KITTI names outside the 50) + "other" = 54 names (CLOSED_SET).

Every backend (OpenAI-compatible server, local transformers checkpoint, heuristic stand-in)
implements `Judge.judge(requests) -> outcomes` and answers with a `Judgment`.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ...categories import OMNI3D_50_NAMES
from ...render import CropTransform

EXTRA_CLASSES = ("tram", "monitor", "potted plant", "other")
CLOSED_SET: tuple[str, ...] = tuple(OMNI3D_50_NAMES) + EXTRA_CLASSES
assert len(CLOSED_SET) == 54 and len(set(CLOSED_SET)) == 54

Agreement = Literal["agree", "uncertain", "conflict"]
Occlusion = Literal["none", "partial", "heavy"]
EdgeTruncation = Literal["none", "partial", "heavy"]
BoxTightness = Literal["tight", "loose", "wrong"]
ImageQuality = Literal["good", "fair", "poor"]
Category = Literal[CLOSED_SET]  # type: ignore[valid-type]

LEVELS: dict[str, tuple[str, ...]] = {
    "category_agreement": get_args(Agreement),
    "occlusion": get_args(Occlusion),
    "edge_truncation": get_args(EdgeTruncation),
    "box_tightness": get_args(BoxTightness),
    "image_quality": get_args(ImageQuality),
}
GRADED_FIELDS = ("occlusion", "edge_truncation", "box_tightness", "image_quality")
JUDGMENT_COLUMNS = ("recognizable", "predicted_category", "category_agreement", *GRADED_FIELDS, "rationale")


class Judgment(BaseModel):
    """One structured answer of the judge (the JSON object the VLM must return)."""

    model_config = ConfigDict(extra="forbid")

    recognizable: bool
    predicted_category: Category
    category_agreement: Agreement
    occlusion: Occlusion
    edge_truncation: EdgeTruncation
    box_tightness: BoxTightness
    image_quality: ImageQuality
    rationale: str = Field(description="one short sentence")

    @field_validator("predicted_category", mode="before")
    @classmethod
    def _normalise_category(cls, v: object) -> object:
        return v.strip().lower().replace("_", " ") if isinstance(v, str) else v

    @field_validator("rationale", mode="after")
    @classmethod
    def _clip_rationale(cls, v: str) -> str:
        return v.strip()[:400]


@functools.lru_cache(maxsize=1)
def _schema_json() -> str:
    schema = Judgment.model_json_schema()
    schema["required"] = list(Judgment.model_fields)
    return json.dumps(schema)


def judgment_schema() -> dict:
    """The JSON schema sent to servers that constrain decoding (all keys required, no others)."""
    return json.loads(_schema_json())


SYSTEM_PROMPT = (
    "You audit annotations of a 3D object detection dataset. You look at one image crop "
    "and answer with a single JSON object, nothing else."
)

USER_PROMPT_TEMPLATE = """\
The image is a {size}x{size} crop centred on one annotated object. The red rectangle is the \
annotation's 2D bounding box; black areas are outside the original image. The annotation claims \
the object is: "{claimed}".
Judge the object inside the red rectangle and answer with one JSON object with exactly these keys:
- "recognizable": true if an object is actually visible inside the red rectangle and can be identified, else false.
- "predicted_category": your own category for that object, one of: {categories}. Use "other" if none fits.
- "category_agreement": "agree" if it is the claimed category (or a synonym or subtype of it), \
"uncertain" if you cannot tell or the two are closely related, "conflict" if it is clearly a different kind of object.
- "occlusion": how much of the object is hidden by other objects: "none", "partial", or "heavy" (about half or more hidden).
- "edge_truncation": how much of the object is cut off by the image border: "none", "partial", or "heavy" (about half or more cut off).
- "box_tightness": how well the red rectangle fits the object: "tight", "loose" (noticeably too large, too small or shifted), \
or "wrong" (it misses most of the object or encloses a different thing).
- "image_quality": "good", "fair", or "poor" (too blurry, dark, overexposed, or with rendering artefacts to judge the object).
- "rationale": one short sentence explaining the judgment.
Answer with the JSON object only."""


def render_prompt(claimed: str, size: int = 336) -> str:
    """The user text for one crop."""
    return USER_PROMPT_TEMPLATE.format(size=size, claimed=claimed, categories=", ".join(CLOSED_SET))


def prompt_spec() -> dict:
    """Everything that defines the question, as recorded in the run description."""
    return {
        "system": SYSTEM_PROMPT,
        "user_template": USER_PROMPT_TEMPLATE,
        "closed_set": list(CLOSED_SET),
        "schema": judgment_schema(),
    }


def prompt_hash() -> str:
    """A short hash of the prompt, closed set and schema: part of every cache key."""
    return _hash_of(SYSTEM_PROMPT, USER_PROMPT_TEMPLATE, CLOSED_SET)


@functools.lru_cache(maxsize=8)
def _hash_of(system: str, template: str, closed_set: tuple[str, ...]) -> str:
    spec = {
        "system": system,
        "user_template": template,
        "closed_set": list(closed_set),
        "schema": json.loads(_schema_json()),
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def is_set_box(box) -> bool:
    """A usable x1, y1, x2, y2 box: present, finite, positive area (Omni3D marks unset boxes with -1s)."""
    if box is None:
        return False
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    return b.size == 4 and bool(np.all(np.isfinite(b))) and b[2] > b[0] and b[3] > b[1] and not np.all(b == -1)


class MalformedAnswer(ValueError):
    """The judge answered, but not with a valid Judgment."""


def parse_judgment(text: str) -> Judgment:
    """The first JSON object in the answer (code fences and chatter around it tolerated), validated."""
    start = text.find("{")
    if start < 0:
        raise MalformedAnswer(f"no JSON object in answer {text[:120]!r}")
    try:
        obj, _ = json.JSONDecoder().raw_decode(text[start:])
    except json.JSONDecodeError as exc:
        raise MalformedAnswer(f"invalid JSON ({exc.msg} at char {exc.pos}) in answer {text[:120]!r}") from None
    try:
        return Judgment.model_validate(obj)
    except ValidationError as exc:
        errs = "; ".join(f"{'.'.join(map(str, e['loc'])) or '<root>'}: {e['msg']}" for e in exc.errors()[:4])
        raise MalformedAnswer(f"answer does not match the schema: {errs}") from None


def keep_decision(j: Judgment, claimed: str) -> tuple[bool, str]:
    """The paper's keep rule; the reason names the first failing field (or says all passed)."""
    if not j.recognizable:
        return False, "recognizable=false"
    if j.category_agreement == "conflict":
        return False, f"category_agreement=conflict (claimed {claimed!r}, predicted {j.predicted_category!r})"
    for name in GRADED_FIELDS:
        value = getattr(j, name)
        if value == LEVELS[name][-1]:
            return False, f"{name}={value} (worst level)"
    return True, "kept: recognizable, no category conflict, no field at its worst level"


@dataclass(frozen=True)
class JudgeRequest:
    """One crop to judge. `image` is what a VLM sees (crop + red box); `clean` is the same crop
    without the box, for image statistics; geometry and metadata travel along for the stand-in."""

    ann_id: int
    claimed_category: str
    image: np.ndarray  # (S, S, 3) uint8 RGB with the red 2D box
    clean: np.ndarray  # (S, S, 3) uint8 RGB
    transform: CropTransform
    box_xyxy: tuple[float, float, float, float]  # the drawn box, original image pixels
    image_wh: tuple[int, int]
    meta: dict = field(default_factory=dict)  # visibility, truncation, iou_tight_proj, bbox2D_proj
    patch: np.ndarray | None = None  # (h, w, 3) the box region at source resolution (never upsampled)

    @property
    def image_sha256(self) -> str:
        return hashlib.sha256(np.ascontiguousarray(self.image).tobytes()).hexdigest()


@dataclass
class JudgeOutcome:
    """What a backend made of one request: a judgment, or an error saying why not.

    status: "ok" (judgment set), "malformed" (answers never validated: a reject), or
    "unavailable" (the backend could not be reached after its retries: nothing is decided,
    the stage fails and a rerun asks again).
    """

    ann_id: int
    status: Literal["ok", "malformed", "unavailable"]
    judgment: Judgment | None = None
    error: str = ""
    raw: str = ""
    attempts: int = 1
    cached: bool = False


class Judge(Protocol):
    """A semantic judge backend. `backend` and `model` are written into every output row."""

    backend: str
    model: str

    def judge(self, requests: Sequence[JudgeRequest]) -> list[JudgeOutcome]:
        """One outcome per request, in order."""
        ...

    def describe(self) -> dict:
        """Settings for the run description (never a secret)."""
        ...

    def close(self) -> None: ...


class JudgeUnavailable(RuntimeError):
    """Raised by the stage when some requests could not be answered (server down, timeouts)."""

"""The CoT targets' vocabulary and validator (refineany3d.curation.cot; paper App. "Chain-of-Thought
Reasoning Targets"): the sample / caption / step types, the two interfaces (Captioner, Composer),
the size and enclosure vocabularies, and `validate_cot` / `validate_caption`. The lowest layer of
the package: templates, remote and pipeline import it, it imports none of them.
"""

from __future__ import annotations

import hashlib
import math
import random
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ...actions import Action, Direction, Magnitude, action_line
from ...categories import supercategory

STAGE = "cot"
FRAMINGS = ("size", "enclosure", "mixed")
REQUIRED_COLUMNS = (
    "sample_id",
    "ann_id",
    "target_direction",
    "target_magnitude",
    "target_tokens",
    "crop_path",
    "crop_x0",
    "crop_y0",
    "crop_scale",
    "crop_size",
    "K",
    "center_cam",
    "dimensions",
    "R_cam",
    "category_name",
    "dataset",
)
OPTIONAL_COLUMNS = ("r", "split", "slot", "gt_center_cam")
MAX_WORDS = {"identify": 40, "recall": 45, "evidence": 75, "decision": 40}
MAX_CAPTION_WORDS = 25


# ---------------------------------------------------------------------------------------------
# Vocabularies. The size cue talks about apparent size; the enclosure cue about containment.
# A non-mixed CoT must use its own cue and never a term of the other one (in any step).
# Matching is on lower-cased word tokens: a term is an exact word, a word stem (prefix) or a
# phrase of whole words.
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Vocabulary:
    """Explicit term lists of one cue."""

    words: frozenset[str]
    stems: tuple[str, ...]
    phrases: tuple[str, ...]

    def find(self, words: list[str], padded: str) -> str | None:
        """A term used in a tokenised text (padded = ' ' + ' '.join(words) + ' '): the first exact
        word in text order, else the first stem, else the first phrase (deterministic)."""
        if not self.words.isdisjoint(words):
            return next(w for w in words if w in self.words)
        for st in self.stems:
            if " " + st in padded:
                return next(w for w in words if w.startswith(st))
        for p in self.phrases:
            if f" {p} " in padded:
                return p
        return None

    def terms(self) -> list[str]:
        return sorted(self.words) + [s + "*" for s in self.stems] + list(self.phrases)


def _phrases(heads: Sequence[str], tails: Sequence[str]) -> tuple[str, ...]:
    return tuple(f"{h} {t}" for h in heads for t in tails)


SIZE_VOCAB = Vocabulary(
    words=frozenset(
        "smaller larger bigger tinier undersized oversized size sizes sized sizing scale scales scaled "
        "shrunk shrunken shrink shrinks inflated dwarf dwarfs dwarfed proportion proportions".split()
    ),
    stems=(),
    phrases=_phrases(["too"], ["small", "large", "big", "tiny"]),
)
ENCLOSURE_VOCAB = Vocabulary(
    words=frozenset(
        "protrusion protrusions jut juts jutted jutting loose loosely looser slack gap gaps snug snugly hug "
        "hugs hugged hugging inside within flush".split()
    ),
    stems=("enclos", "protrud", "spill", "contain", "wrap", "envelop", "encompass"),
    phrases=_phrases(["stick", "sticks", "sticking", "stuck", "poke", "pokes", "poked", "poking"], ["out"])
    + _phrases(["extend", "extends", "extended", "extending"], ["past", "beyond", "out"])
    + _phrases(["empty", "unused", "spare", "extra", "free", "leftover"], ["space", "volume", "room"])
    + _phrases(["tight", "tightly"], ["fit", "fits", "fitting"])
    + _phrases(["fit", "fits"], ["tightly", "closely"]),
)
# The regex-free term lists, as recorded in the run description and quoted in the composer prompt.
SIZE_TERMS = tuple(SIZE_VOCAB.terms())
ENCLOSURE_TERMS = tuple(ENCLOSURE_VOCAB.terms())
WORD_RE = re.compile(r"[a-z]+(?:'[a-z]+)?")

# Quantities with units. Digits + unit anywhere; spelled-out numbers + a spelled unit word.
UNIT = (
    r"(?:millimet(?:er|re)s?|centimet(?:er|re)s?|kilomet(?:er|re)s?|decimet(?:er|re)s?|met(?:er|re)s?|"
    r"mm|cm|dm|km|m|inch(?:es)?|in|foot|feet|ft|yards?|yd|miles?|mi)"
)
UNIT_WORD = (
    r"(?:millimet(?:er|re)s?|centimet(?:er|re)s?|kilomet(?:er|re)s?|decimet(?:er|re)s?|met(?:er|re)s?|"
    r"inch(?:es)?|feet|foot|yards?|miles?)"
)
UNIT_HINTS = ("met", "inch", "feet", "foot", "yard", "mile")  # cheap pre-check before WORD_QUANTITY_RE
NUMBER = r"\d+(?:[.,]\d+)*"
NUMBER_WORDS = (
    r"(?:zero|one|two|three|four|five|six|seven|eight|nine|ten|eleven|twelve|thirteen|fourteen|fifteen|"
    r"sixteen|seventeen|eighteen|nineteen|twenty|thirty|forty|fifty|sixty|seventy|eighty|ninety|hundred|"
    r"thousand|half|few|several|couple|dozen|quarter)"
)
DIGIT_QUANTITY_RE = re.compile(rf"{NUMBER}\s*(?:(?:-|–|—|to|and|or)\s*{NUMBER}\s*)?{UNIT}\b", re.IGNORECASE)
WORD_QUANTITY_RE = re.compile(
    rf"\b{NUMBER_WORDS}(?:[\s-]+(?:{NUMBER_WORDS}|and|or|a|an|of))*\s+{UNIT_WORD}\b"
    rf"|\b(?:a|an)\s+(?:millimet|centimet|met|kilomet)(?:er|re)\b|\ban inch\b",
    re.IGNORECASE,
)
DIGIT_RE = re.compile(r"\d")
HEDGE_RE = re.compile(
    r"\b(?:around|about|roughly|approximately|typically|usually|generally|some|commonly|often|"
    r"tend to|rule of thumb|on the order of)\b|~"
)
TOKEN_RE = re.compile(r"<[a-z_]+>|\baction\s*:", re.IGNORECASE)

# Decision wording: which direction / magnitude a decision sentence states (lower-cased phrases).
NEGATION_WORDS = ("not ", "neither ", "nor ", "never ", "no longer ", "isn't ")
NEGATED_RE = re.compile(
    r"\b(?:not|neither|nor|never|no longer|isn't)\s+(?:at\s+)?(?:the\s+)?(?:too\s+)?"
    r"(?:close|near|far|distant|closer|farther|nearer|further|deep|shallow|right depth|"
    r"correct depth|right|correct|accurate)\b"
)
DIRECTION_PHRASES = {
    Direction.CLOSER: (
        "closer",
        "nearer",
        "toward the camera",
        "towards the camera",
        "too far",
        "too distant",
        "too deep",
        "overestimated",
    ),
    Direction.FARTHER: (
        "farther",
        "further",
        "away from the camera",
        "too close",
        "too near",
        "too shallow",
        "underestimated",
    ),
    Direction.OK: (
        "right depth",
        "correct depth",
        "needs no",
        "requires no",
        "well placed",
        "correctly placed",
        "stay where it is",
        "stays where it is",
        "keep its current depth",
        "keeps its current depth",
        "already aligned",
        "accurate",
    )
    + _phrases(["no", "no depth"], ["correction", "adjustment", "change", "move", "shift"]),
}
_DIRECTION_PADDED = {d: tuple(f" {p} " for p in phrases) for d, phrases in DIRECTION_PHRASES.items()}
STEP_NOUNS = ("step", "move", "shift", "correction", "adjustment", "push", "nudge", "amount")
MAGNITUDE_ADJECTIVES = {
    Magnitude.SMALL: ("small", "slight", "minor", "modest", "little", "tiny"),
    Magnitude.MEDIUM: ("medium", "moderate", "intermediate", "midsize"),
    Magnitude.LARGE: ("large", "big", "major", "substantial", "considerable", "huge", "significant"),
}
MAGNITUDE_BIGRAMS = {m: frozenset((a, n) for a in adjs for n in STEP_NOUNS) for m, adjs in MAGNITUDE_ADJECTIVES.items()}


@dataclass(frozen=True)
class CotTarget:
    """What the composer is told about one sample (never the GT box's metric values)."""

    sample_id: str
    ann_id: int
    category: str
    action: Action
    framing: str
    recall_skipped: bool
    caption: str
    scene: str
    viewpoint: str


@dataclass(frozen=True)
class CotSteps:
    """The four steps of one CoT; recall is "" when skipped."""

    identify: str
    recall: str
    evidence: str
    decision: str

    def prose(self) -> str:
        return " ".join(s.strip() for s in (self.identify, self.recall, self.evidence, self.decision) if s.strip())

    def items(self) -> list[tuple[str, str]]:
        return [
            ("identify", self.identify),
            ("recall", self.recall),
            ("evidence", self.evidence),
            ("decision", self.decision),
        ]


@dataclass(frozen=True)
class CaptionRequest:
    """One crop to caption (the first sample of an annotation; all its samples share the crop)."""

    key: str
    ann_id: int
    category: str
    crop_path: Path
    crop: dict
    K: np.ndarray  # (3, 3)
    center_cam: np.ndarray  # (3,)
    dimensions: np.ndarray  # (3,) [w, h, l]
    R_cam: np.ndarray  # (3, 3)
    dataset: str
    scene: str
    viewpoint: str


class BadAnswer(ValueError):
    """A backend answered, but the answer cannot be parsed into what was asked (counts as an invalid attempt)."""


class CaptionUnavailable(ValueError):
    """The crop cannot be captioned (file missing or unreadable): every sample of it is rejected."""


class Captioner(Protocol):
    backend_id: str
    is_standin: bool

    def caption(self, req: CaptionRequest, attempt: int, feedback: str) -> str: ...

    def describe(self) -> dict: ...


class Composer(Protocol):
    backend_id: str
    is_standin: bool

    def compose(self, target: CotTarget, attempt: int, feedback: str, rng: random.Random) -> CotSteps: ...

    def can_recall(self, category: str) -> bool:
        """Whether the composer has world knowledge of this category's size (else Recall is skipped)."""
        ...

    def describe(self) -> dict: ...


# ---------------------------------------------------------------------------------------------
# Per-sample draws
# ---------------------------------------------------------------------------------------------
def sample_rng(seed: int, sample_id: str) -> random.Random:
    """The sample's own RNG: independent of row order, shard and backend."""
    digest = hashlib.blake2b(f"{int(seed)}\x1f{sample_id}".encode(), digest_size=8).digest()
    return random.Random(int.from_bytes(digest, "little"))


def draw_framing(rng: random.Random, weights: dict[str, float]) -> str:
    u, acc = rng.random(), 0.0
    for name in FRAMINGS:
        acc += weights[name]
        if u < acc:
            return name
    return FRAMINGS[-1]


def draw_recall_skipped(rng: random.Random, p_skip: float) -> bool:
    return rng.random() < p_skip


def stable_int(*parts: object, bits: int = 31) -> int:
    """A process-independent integer hash (Python's hash() is salted per process)."""
    digest = hashlib.blake2b("\x1f".join(map(str, parts)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & ((1 << bits) - 1)


# ---------------------------------------------------------------------------------------------
# Metadata hints (used by both backends): scene regime and viewpoint
# ---------------------------------------------------------------------------------------------
SCENE_BY_DATASET = (
    ("tabletop", ("objectron", "tabletop")),
    ("street", ("kitti", "nuscenes", "waymo", "street", "road", "city", "urban", "driving")),
    ("indoor", ("sunrgbd", "hypersim", "arkit", "scannet", "indoor", "room", "home")),
)
TABLETOP_CATEGORIES = frozenset(
    {
        "bottle",
        "camera",
        "cereal box",
        "cup",
        "laptop",
        "shoes",
        "bowl",
        "phone",
        "mouse",
        "glass",
        "mug",
        "book",
        "books",
        "remote",
        "pen",
        "keyboard",
        "toaster",
        "tray",
        "tissues",
        "plates",
        "utensils",
        "kitchen pan",
        "toilet paper",
        "stationery",
    }
)
FACING_CATEGORIES = frozenset(
    {"car", "van", "truck", "bus", "tram", "trailer", "motorcycle", "bicycle", "cyclist", "pedestrian", "person"}
)


def scene_regime(dataset: str, category: str) -> str:
    """street / indoor / tabletop from the dataset name, else from the category."""
    name = dataset.lower().replace("-", "").replace("_", "")
    for regime, keys in SCENE_BY_DATASET:
        if any(k in name for k in keys):
            return regime
    if supercategory(category) in ("person", "vehicle & road"):
        return "street"
    return "tabletop" if category in TABLETOP_CATEGORIES else "indoor"


def viewpoint(center_cam: np.ndarray, R_cam: np.ndarray, category: str) -> str:
    """'viewed from behind and slightly from above': elevation of the camera over the object's centre
    (camera +y is down, so an object below the optical axis is seen from above) and, for objects
    with a front (vehicles, people), the heading against the viewing ray. Both are invariant to a
    shift along the ray, so perturbed and GT boxes give the same hint."""
    x, y, z = (float(v) for v in center_cam)
    elev = math.degrees(math.atan2(y, math.hypot(x, z)))
    vertical = (
        "from above"
        if elev > 25
        else "slightly from above"
        if elev > 8
        else "at eye level"
        if elev > -8
        else "from below"
    )
    if category not in FACING_CATEGORIES:
        return ("seen " if vertical == "at eye level" else "viewed ") + vertical
    head = np.asarray(R_cam, dtype=np.float64).reshape(3, 3)[:, 0]  # local +x (the front) in the camera frame
    h, ray = np.array([head[0], head[2]]), np.array([x, z])
    cos = float(h @ ray / max(np.linalg.norm(h) * np.linalg.norm(ray), 1e-12))
    facing = "from the front" if cos < -0.7 else "from behind" if cos > 0.7 else "from the side"
    return f"viewed {facing}" + ("" if vertical == "at eye level" else f" and {vertical}")


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------
def significant_digits(number: str) -> int:
    digits = number.replace(",", "").replace(".", "").lstrip("0").rstrip("0")
    return max(len(digits), 1)


@dataclass(frozen=True)
class StepView:
    """A step lower-cased and tokenised once for every rule."""

    text: str
    low: str
    words: list[str]
    padded: str


def step_view(text: str) -> StepView:
    low = text.lower()
    words = WORD_RE.findall(low)
    return StepView(text, low, words, " " + " ".join(words) + " ")


def find_quantity(view: StepView) -> str | None:
    """The first number-with-unit of a step (digits or spelled out), else None."""
    if DIGIT_RE.search(view.low):
        m = DIGIT_QUANTITY_RE.search(view.text)
        if m:
            return m.group(0)
    if any(h in view.low for h in UNIT_HINTS):
        m = WORD_QUANTITY_RE.search(view.text)
        if m:
            return m.group(0)
    return None


def check_units(views: dict[str, StepView]) -> list[str]:
    """Metric quantities only inside Recall; no digits at all in Evidence and Decision."""
    out = []
    for name, v in views.items():
        if name == "recall" or not v.text:
            continue
        q = find_quantity(v)
        if q:
            out.append(f"metric quantity {q!r} in the {name} step (units are allowed only in Recall)")
        if name in ("evidence", "decision") and DIGIT_RE.search(v.low):
            out.append(f"a number in the {name} step (no numeric distances outside Recall)")
    return out


def check_recall(view: StepView) -> list[str]:
    """An approximate, hedged, generic range: at least one quantity, each with <= 2 significant digits."""
    out = [] if find_quantity(view) else ["the recall step states no approximate size range with units"]
    if not HEDGE_RE.search(view.low):
        out.append("the recall step has no approximate wording (around / about / typically ...)")
    for q in DIGIT_QUANTITY_RE.findall(view.text):
        for number in re.findall(NUMBER, q):
            if significant_digits(number) > 2:
                out.append(f"recall value {number!r} is too precise (at most 2 significant digits)")
    return out


def check_structure(views: dict[str, StepView], target: CotTarget) -> list[str]:
    out = []
    for name, v in views.items():
        if name == "recall" and target.recall_skipped:
            if v.text.strip():
                out.append("a recall step was written although recall is skipped for this sample")
            continue
        n_words = len(v.text.split())
        if not n_words:
            out.append(f"the {name} step is empty")
        elif n_words > MAX_WORDS[name]:
            out.append(f"the {name} step has {n_words} words (max {MAX_WORDS[name]})")
        if ("<" in v.text or "action" in v.low) and TOKEN_RE.search(v.text):
            out.append(f"the {name} step contains an action token or 'Action:' (only the last line may)")
    return out


_NAMES: dict[str, tuple[str, ...]] = {}


def object_names(category: str) -> tuple[str, ...]:
    """Tokenised names that identify the object: the category, its singular phrase and plural."""
    if category not in _NAMES:
        from .nouns import noun_forms

        forms = {category, *noun_forms(category)}
        _NAMES[category] = tuple(" " + " ".join(WORD_RE.findall(f.lower())) + " " for f in forms)
    return _NAMES[category]


def check_identify(view: StepView, category: str) -> list[str]:
    if any(n in view.padded for n in object_names(category)):
        return []
    return [f"the identify step does not name the object ({category!r})"]


def check_framing(views: dict[str, StepView], framing: str) -> list[str]:
    ev = views["evidence"]
    words = [w for v in views.values() for w in v.words]
    padded = " " + " ".join(words) + " "
    out = []
    if framing == "size":
        hit = ENCLOSURE_VOCAB.find(words, padded)
        if hit:
            out.append(f"enclosure vocabulary {hit!r} in a size-only CoT")
        if not SIZE_VOCAB.find(ev.words, ev.padded):
            out.append("size-only evidence uses no size cue")
    elif framing == "enclosure":
        hit = SIZE_VOCAB.find(words, padded)
        if hit:
            out.append(f"size vocabulary {hit!r} in an enclosure-only CoT")
        if not ENCLOSURE_VOCAB.find(ev.words, ev.padded):
            out.append("enclosure-only evidence uses no enclosure cue")
    elif not (SIZE_VOCAB.find(ev.words, ev.padded) and ENCLOSURE_VOCAB.find(ev.words, ev.padded)):
        out.append("mixed evidence must use both the size and the enclosure cue")
    return out


def stated_directions(view: StepView) -> set[Direction]:
    padded = view.padded
    if any(n in view.low for n in NEGATION_WORDS):
        padded = step_view(NEGATED_RE.sub(" ", view.low)).padded
    return {d for d, phrases in _DIRECTION_PADDED.items() if any(p in padded for p in phrases)}


def stated_magnitudes(view: StepView) -> set[Magnitude]:
    bigrams = set(zip(view.words, view.words[1:]))
    return {m for m, allowed in MAGNITUDE_BIGRAMS.items() if bigrams & allowed}


def check_decision(view: StepView, action: Action) -> list[str]:
    """The decision states the GT direction (and nothing else) and, unless ok, the GT step size."""
    out = []
    dirs = stated_directions(view)
    if dirs != {action.direction}:
        said = "/".join(sorted(d.name.lower() for d in dirs)) or "no direction"
        out.append(f"the decision states {said}, the target is {action.direction.name.lower()}")
    mags = stated_magnitudes(view)
    want = set() if action.magnitude is Magnitude.NONE else {action.magnitude}
    if mags != want:
        said = "/".join(sorted(m.name.lower() for m in mags)) or "no step size"
        out.append(f"the decision states {said}, the target step is {action.magnitude.name.lower()}")
    return out


def check_action_line(target_text: str, action: Action) -> list[str]:
    """The target ends with exactly one canonical Action line carrying the GT tokens."""
    lines = target_text.rstrip("\n").split("\n")
    want = action_line(action)
    action_lines = [ln for ln in lines if ln.strip().lower().startswith("action")]
    if not action_lines:
        return ["no Action line at the end of the target"]
    if lines[-1] != want:
        return [f"the last line {lines[-1]!r} is not the canonical {want!r}"]
    if len(action_lines) > 1:
        return [f"{len(action_lines)} Action lines (exactly one allowed)"]
    return []


def validate_cot(steps: CotSteps, target_text: str, target: CotTarget) -> list[str]:
    """Every rule a CoT breaks, in a fixed order (the first one is the reject reason)."""
    views = {name: step_view(text) for name, text in steps.items()}
    out = check_structure(views, target)
    out += check_units(views)
    if steps.recall.strip() and not target.recall_skipped:
        out += check_recall(views["recall"])
    out += check_identify(views["identify"], target.category)
    out += check_framing(views, target.framing)
    out += check_decision(views["decision"], target.action)
    out += check_action_line(target_text, target.action)
    return out


def compose_target_text(steps: CotSteps, action: Action) -> str:
    return steps.prose() + "\n" + action_line(action)


def normalise_caption(text: str) -> str:
    """One line, no trailing full stop, a leading article lower-cased ('A red car' -> 'a red car')."""
    text = " ".join(str(text).strip().strip("\"'").split()).rstrip(".")
    if re.match(r"^(A|An|The)\b", text):
        text = text[0].lower() + text[1:]
    return text


def validate_caption(caption: str) -> list[str]:
    if not caption:
        return ["the caption is empty"]
    out = []
    if len(caption.split()) > MAX_CAPTION_WORDS:
        out.append(f"the caption has {len(caption.split())} words (max {MAX_CAPTION_WORDS})")
    q = find_quantity(step_view(caption))
    if q:
        out.append(f"metric quantity {q!r} in the caption")
    if TOKEN_RE.search(caption):
        out.append("the caption contains an action token")
    return out


__all__ = [
    "BadAnswer",
    "CaptionRequest",
    "CaptionUnavailable",
    "Captioner",
    "Composer",
    "CotSteps",
    "CotTarget",
    "DIGIT_QUANTITY_RE",
    "DIGIT_RE",
    "DIRECTION_PHRASES",
    "ENCLOSURE_TERMS",
    "ENCLOSURE_VOCAB",
    "FACING_CATEGORIES",
    "FRAMINGS",
    "HEDGE_RE",
    "MAGNITUDE_ADJECTIVES",
    "MAGNITUDE_BIGRAMS",
    "MAX_CAPTION_WORDS",
    "MAX_WORDS",
    "NEGATED_RE",
    "NEGATION_WORDS",
    "NUMBER",
    "NUMBER_WORDS",
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "SCENE_BY_DATASET",
    "SIZE_TERMS",
    "SIZE_VOCAB",
    "STAGE",
    "STEP_NOUNS",
    "StepView",
    "TABLETOP_CATEGORIES",
    "TOKEN_RE",
    "UNIT",
    "UNIT_HINTS",
    "UNIT_WORD",
    "Vocabulary",
    "WORD_QUANTITY_RE",
    "WORD_RE",
    "check_action_line",
    "check_decision",
    "check_framing",
    "check_identify",
    "check_recall",
    "check_structure",
    "check_units",
    "compose_target_text",
    "draw_framing",
    "draw_recall_skipped",
    "find_quantity",
    "normalise_caption",
    "object_names",
    "sample_rng",
    "scene_regime",
    "significant_digits",
    "stable_int",
    "stated_directions",
    "stated_magnitudes",
    "step_view",
    "validate_caption",
    "validate_cot",
    "viewpoint",
]

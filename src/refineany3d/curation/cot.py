"""Stage `cot`: a chain-of-thought reasoning target for every training sample (paper App.
"Chain-of-Thought Reasoning Targets").

Two models split the work, behind two interfaces:
  * a **captioner** (a VLM in the paper) names the object of a crop and its salient appearance
    ("a black car viewed from behind on a street"); it never judges the wireframe;
  * a **composer** (a text LLM) writes the four steps from the caption and the sample metadata
    (category, GT direction, GT magnitude, framing, scene hint):
    Identify -> Recall (skipped in 30 %) -> Visual evidence -> Decision.

Per sample the framing (size-only / enclosure-only / mixed, weights 0.4 / 0.4 / 0.2) and the
recall skip are drawn from a per-sample RNG seeded by (seed, sample_id), so the output is
deterministic. Every CoT is validated (`validate_cot`): no number with a unit outside the Recall
step, an approximate and hedged Recall, a non-mixed framing never using the other framing's
vocabulary (SIZE_TERMS / ENCLOSURE_TERMS), a decision that states exactly the GT direction and
magnitude, and a target that ends with the canonical Action line. An invalid CoT is composed
again (with the reason as feedback) up to `max_attempts` times, then rejected with the reason.

Backends: `template` = the offline stand-ins (`TemplateCaptioner` "template-standin-captioner",
`TemplateComposer` "template-standin", in cot_templates.py), `openai` = two OpenAI-compatible
chat models (cot_remote.py). The training target is `cot_text + "\\n" + action_line`.

Run as the DVC stage `python -m stages.cot`, or call `run_cot_stage` (the Prefect flow
`flows/cot.py` calls `run_cot_shard` + `merge_cot_shards`).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import multiprocessing as mp
import random
import re
import subprocess
import threading
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from ..actions import ALL_ACTIONS, Action, Direction, Magnitude, action_line, target_action
from ..categories import supercategory
from ..config import CotConfig
from ..errors import DataError
from ..io.atomic import atomic_write_bytes, atomic_write_json

STAGE = "cot"
FRAMINGS = ("size", "enclosure", "mixed")
REQUIRED_COLUMNS = ("sample_id", "ann_id", "target_direction", "target_magnitude", "target_tokens", "crop_path",
                    "crop_x0", "crop_y0", "crop_scale", "crop_size", "K", "center_cam", "dimensions", "R_cam",
                    "category_name", "dataset")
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
    words=frozenset("smaller larger bigger tinier undersized oversized size sizes sized sizing scale scales scaled "
                    "shrunk shrunken shrink shrinks inflated dwarf dwarfs dwarfed proportion proportions".split()),
    stems=(),
    phrases=_phrases(["too"], ["small", "large", "big", "tiny"]))
ENCLOSURE_VOCAB = Vocabulary(
    words=frozenset("protrusion protrusions jut juts jutted jutting loose loosely looser slack gap gaps snug snugly hug "
                    "hugs hugged hugging inside within flush".split()),
    stems=("enclos", "protrud", "spill", "contain", "wrap", "envelop", "encompass"),
    phrases=_phrases(["stick", "sticks", "sticking", "stuck", "poke", "pokes", "poked", "poking"], ["out"])
    + _phrases(["extend", "extends", "extended", "extending"], ["past", "beyond", "out"])
    + _phrases(["empty", "unused", "spare", "extra", "free", "leftover"], ["space", "volume", "room"])
    + _phrases(["tight", "tightly"], ["fit", "fits", "fitting"])
    + _phrases(["fit", "fits"], ["tightly", "closely"]))
# The regex-free term lists, as recorded in the run description and quoted in the composer prompt.
SIZE_TERMS = tuple(SIZE_VOCAB.terms())
ENCLOSURE_TERMS = tuple(ENCLOSURE_VOCAB.terms())
WORD_RE = re.compile(r"[a-z]+(?:'[a-z]+)?")

# Quantities with units. Digits + unit anywhere; spelled-out numbers + a spelled unit word.
UNIT = (r"(?:millimet(?:er|re)s?|centimet(?:er|re)s?|kilomet(?:er|re)s?|decimet(?:er|re)s?|met(?:er|re)s?|"
        r"mm|cm|dm|km|m|inch(?:es)?|in|foot|feet|ft|yards?|yd|miles?|mi)")
UNIT_WORD = (r"(?:millimet(?:er|re)s?|centimet(?:er|re)s?|kilomet(?:er|re)s?|decimet(?:er|re)s?|met(?:er|re)s?|"
             r"inch(?:es)?|feet|foot|yards?|miles?)")
UNIT_HINTS = ("met", "inch", "feet", "foot", "yard", "mile")  # cheap pre-check before WORD_QUANTITY_RE
NUMBER = r"\d+(?:[.,]\d+)*"
NUMBER_WORDS = (r"(?:zero|one|two|three|four|five|six|seven|eight|nine|ten|eleven|twelve|thirteen|fourteen|fifteen|"
                r"sixteen|seventeen|eighteen|nineteen|twenty|thirty|forty|fifty|sixty|seventy|eighty|ninety|hundred|"
                r"thousand|half|few|several|couple|dozen|quarter)")
DIGIT_QUANTITY_RE = re.compile(rf"{NUMBER}\s*(?:(?:-|–|—|to|and|or)\s*{NUMBER}\s*)?{UNIT}\b", re.IGNORECASE)
WORD_QUANTITY_RE = re.compile(rf"\b{NUMBER_WORDS}(?:[\s-]+(?:{NUMBER_WORDS}|and|or|a|an|of))*\s+{UNIT_WORD}\b"
                              rf"|\b(?:a|an)\s+(?:millimet|centimet|met|kilomet)(?:er|re)\b|\ban inch\b", re.IGNORECASE)
DIGIT_RE = re.compile(r"\d")
HEDGE_RE = re.compile(r"\b(?:around|about|roughly|approximately|typically|usually|generally|some|commonly|often|"
                      r"tend to|rule of thumb|on the order of)\b|~")
TOKEN_RE = re.compile(r"<[a-z_]+>|\baction\s*:", re.IGNORECASE)

# Decision wording: which direction / magnitude a decision sentence states (lower-cased phrases).
NEGATION_WORDS = ("not ", "neither ", "nor ", "never ", "no longer ", "isn't ")
NEGATED_RE = re.compile(r"\b(?:not|neither|nor|never|no longer|isn't)\s+(?:at\s+)?(?:the\s+)?(?:too\s+)?"
                        r"(?:close|near|far|distant|closer|farther|nearer|further|deep|shallow|right depth|"
                        r"correct depth|right|correct|accurate)\b")
DIRECTION_PHRASES = {
    Direction.CLOSER: ("closer", "nearer", "toward the camera", "towards the camera", "too far", "too distant",
                       "too deep", "overestimated"),
    Direction.FARTHER: ("farther", "further", "away from the camera", "too close", "too near", "too shallow",
                        "underestimated"),
    Direction.OK: ("right depth", "correct depth", "needs no", "requires no", "well placed", "correctly placed",
                   "stay where it is", "stays where it is", "keep its current depth", "keeps its current depth",
                   "already aligned", "accurate")
    + _phrases(["no", "no depth"], ["correction", "adjustment", "change", "move", "shift"]),
}
_DIRECTION_PADDED = {d: tuple(f" {p} " for p in phrases) for d, phrases in DIRECTION_PHRASES.items()}
STEP_NOUNS = ("step", "move", "shift", "correction", "adjustment", "push", "nudge", "amount")
MAGNITUDE_ADJECTIVES = {Magnitude.SMALL: ("small", "slight", "minor", "modest", "little", "tiny"),
                        Magnitude.MEDIUM: ("medium", "moderate", "intermediate", "midsize"),
                        Magnitude.LARGE: ("large", "big", "major", "substantial", "considerable", "huge",
                                          "significant")}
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
        return [("identify", self.identify), ("recall", self.recall), ("evidence", self.evidence),
                ("decision", self.decision)]


@dataclass(frozen=True)
class CaptionRequest:
    """One crop to caption (the first sample of an annotation; all its samples share the crop)."""

    key: str
    ann_id: int
    category: str
    crop_path: Path
    crop: dict
    K: np.ndarray        # (3, 3)
    center_cam: np.ndarray  # (3,)
    dimensions: np.ndarray  # (3,) [w, h, l]
    R_cam: np.ndarray    # (3, 3)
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
SCENE_BY_DATASET = (("tabletop", ("objectron", "tabletop")),
                    ("street", ("kitti", "nuscenes", "waymo", "street", "road", "city", "urban", "driving")),
                    ("indoor", ("sunrgbd", "hypersim", "arkit", "scannet", "indoor", "room", "home")))
TABLETOP_CATEGORIES = frozenset({"bottle", "camera", "cereal box", "cup", "laptop", "shoes", "bowl", "phone", "mouse",
                                 "glass", "mug", "book", "books", "remote", "pen", "keyboard", "toaster", "tray",
                                 "tissues", "plates", "utensils", "kitchen pan", "toilet paper", "stationery"})
FACING_CATEGORIES = frozenset({"car", "van", "truck", "bus", "tram", "trailer", "motorcycle", "bicycle", "cyclist",
                               "pedestrian", "person"})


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
    vertical = ("from above" if elev > 25 else "slightly from above" if elev > 8 else
                "at eye level" if elev > -8 else "from below")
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
        from .cot_templates import noun_forms  # the noun table lives with the phrase banks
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


# ---------------------------------------------------------------------------------------------
# Reading samples
# ---------------------------------------------------------------------------------------------
def read_samples(path: str | Path) -> pa.Table:
    path = Path(path)
    if not path.exists():
        raise DataError(path, None, "samples table not found (run the `perturb` stage first)")
    table = pq.read_table(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise DataError(path, "schema", f"missing columns {missing}")
    return table


def table_rows(table: pa.Table) -> list[dict]:
    cols = [c for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS if c in table.column_names]
    data = [table.column(c).to_pylist() for c in cols] + [list(range(table.num_rows))]
    keys = cols + ["_row"]
    return [dict(zip(keys, vals)) for vals in zip(*data)]


def row_action(row: dict) -> Action:
    """The GT action of a row; ValueError when direction / magnitude / tokens / r disagree."""
    try:
        action = Action(Direction(int(row["target_direction"])), Magnitude(int(row["target_magnitude"])))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"invalid target direction/magnitude ({row['target_direction']}, "
                         f"{row['target_magnitude']}): {exc}") from None
    if row["target_tokens"] != action.tokens:
        raise ValueError(f"target_tokens {row['target_tokens']!r} disagree with direction/magnitude ({action.tokens})")
    r = row.get("r")
    if r is not None and math.isfinite(r) and target_action(float(r)) != action:
        raise ValueError(f"target {action.tokens} disagrees with r = {r:.4f} ({target_action(float(r)).tokens})")
    return action


def resolve_crop(crop_path: str, crop_root: Path | None) -> Path:
    p = Path(crop_path)
    if p.is_absolute() or crop_root is None:
        return p
    return crop_root / p


def caption_request(row: dict, crop_root: Path | None) -> CaptionRequest:
    """The crop of a row (crop_path relative to crop_root, perturb's crops folder) and its GT box
    (gt_center_cam when present; center_cam lies on the same camera ray, so hints agree)."""
    center = np.asarray(row.get("gt_center_cam") or row["center_cam"], dtype=np.float64)  # (3,)
    R = np.asarray(row["R_cam"], dtype=np.float64).reshape(3, 3)
    category, dataset = str(row["category_name"]), str(row["dataset"] or "")
    return CaptionRequest(
        key=f"ann{int(row['ann_id'])}", ann_id=int(row["ann_id"]), category=category,
        crop_path=resolve_crop(str(row["crop_path"]), crop_root),
        crop={k: row[k] for k in ("crop_x0", "crop_y0", "crop_scale", "crop_size")},
        K=np.asarray(row["K"], dtype=np.float64).reshape(3, 3), center_cam=center,
        dimensions=np.asarray(row["dimensions"], dtype=np.float64), R_cam=R, dataset=dataset,
        scene=scene_regime(dataset, category), viewpoint=viewpoint(center, R, category))


# ---------------------------------------------------------------------------------------------
# Generation
# ---------------------------------------------------------------------------------------------
@dataclass
class CotContext:
    cfg: CotConfig
    captioner: Captioner
    composer: Composer
    crop_root: Path | None
    source: str


def reject_record(row: dict, source: str, reason: str) -> dict:
    return {"stage": STAGE, "ann_id": int(row["ann_id"]) if row.get("ann_id") is not None else -1,
            "sample_id": str(row.get("sample_id") or ""),
            "record": f"{source}: row {row['_row']} (sample {row.get('sample_id')})", "reason": reason,
            "_row": row["_row"]}


def caption_with_retries(req: CaptionRequest, ctx: CotContext) -> tuple[str | None, str]:
    """(caption, "") or (None, reason)."""
    feedback = ""
    for attempt in range(1, ctx.cfg.max_attempts + 1):
        try:
            caption = normalise_caption(ctx.captioner.caption(req, attempt, feedback))
        except CaptionUnavailable as exc:
            return None, f"caption unavailable: {exc}"
        except BadAnswer as exc:
            problems = [f"unusable caption answer: {exc}"]
        else:
            problems = validate_caption(caption)
            if not problems:
                return caption, ""
        feedback = problems[0]
    return None, f"caption invalid after {ctx.cfg.max_attempts} attempts: {feedback}"


def compose_sample(row: dict, caption: str, req: CaptionRequest, ctx: CotContext) -> tuple[dict | None, dict | None]:
    """(kept record, None) or (None, reject record) for one sample."""
    try:
        action = row_action(row)
    except ValueError as exc:
        return None, reject_record(row, ctx.source, str(exc))
    sid = str(row["sample_id"])
    rng = sample_rng(ctx.cfg.seed, sid)
    framing = draw_framing(rng, ctx.cfg.framing_weights)
    available = ctx.composer.can_recall(req.category)
    skipped = draw_recall_skipped(rng, ctx.cfg.recall_skip) or not available
    target = CotTarget(sid, int(row["ann_id"]), req.category, action, framing, skipped, caption, req.scene,
                       req.viewpoint)
    feedback = ""
    for attempt in range(1, ctx.cfg.max_attempts + 1):
        try:
            steps = ctx.composer.compose(target, attempt, feedback, rng)
        except BadAnswer as exc:
            problems = [f"unusable composer answer: {exc}"]
        else:
            text = compose_target_text(steps, action)
            problems = validate_cot(steps, text, target)
            if not problems:
                return kept_record(row, target, steps, text, attempt, available, ctx), None
        feedback = problems[0]
    return None, reject_record(row, ctx.source, f"invalid CoT after {ctx.cfg.max_attempts} attempts: {feedback}")


def kept_record(row: dict, target: CotTarget, steps: CotSteps, text: str, attempts: int, recall_available: bool,
                ctx: CotContext) -> dict:
    return {"sample_id": target.sample_id, "ann_id": target.ann_id, "framing": target.framing,
            "recall_skipped": target.recall_skipped, "recall_available": recall_available,
            "caption": target.caption, "identify": steps.identify, "recall": steps.recall,
            "evidence": steps.evidence, "decision": steps.decision, "cot_text": text.rsplit("\n", 1)[0],
            "action_line": action_line(target.action), "target_text": text,
            "captioner_backend": ctx.captioner.backend_id, "composer_backend": ctx.composer.backend_id,
            "attempts": attempts, "_row": row["_row"]}


def process_group(rows: list[dict], ctx: CotContext) -> list[tuple[dict | None, dict | None]]:
    """All samples of one annotation: one caption of the shared crop, then one CoT per sample."""
    try:
        req = caption_request(rows[0], ctx.crop_root)
    except (TypeError, ValueError, KeyError) as exc:
        return [(None, reject_record(r, ctx.source, f"bad sample metadata: {exc}")) for r in rows]
    caption, reason = caption_with_retries(req, ctx)
    if caption is None:
        return [(None, reject_record(r, ctx.source, reason)) for r in rows]
    return [compose_sample(r, caption, req, ctx) for r in rows]


def group_rows(rows: list[dict]) -> list[list[dict]]:
    """Rows grouped by (ann_id, crop_path), groups in order of first appearance."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["ann_id"], r["crop_path"]), []).append(r)
    return list(groups.values())


@dataclass
class CotResult:
    kept: pa.Table
    rejects: pa.Table
    stats: dict
    kept_rows: np.ndarray     # (n_kept,) input row of each kept record
    rejects_rows: np.ndarray  # (n_rejected,) input row of each reject


def generate_cot(samples: pa.Table, cfg: CotConfig, captioner: Captioner, composer: Composer,
                 crop_root: Path | None = None, source: str = "samples.parquet", progress: bool = True) -> CotResult:
    """CoT for every row of `samples`; every row ends kept or rejected (records in = kept + rejected)."""
    ctx = CotContext(cfg, captioner, composer, crop_root, source)
    groups = group_rows(table_rows(samples))
    kept, rejected = [], []
    with group_mapper(ctx, len(groups)) as mapper:  # forks (if at all) before tqdm starts its monitor thread
        bar = tqdm(total=samples.num_rows, desc="cot", unit="sample", disable=not progress)
        for outcomes in mapper(groups):
            for k, r in outcomes:
                (kept if k is not None else rejected).append(k if k is not None else r)
            bar.update(len(outcomes))
        bar.close()
    kept.sort(key=lambda r: r["_row"])
    rejected.sort(key=lambda r: r["_row"])
    kept_t, rej_t = kept_table(kept), rejects_table(rejected)
    return CotResult(kept_t, rej_t, cot_stats(kept_t, rej_t, samples.num_rows, captioner, composer),
                     np.array([r["_row"] for r in kept], dtype=np.int64),
                     np.array([r["_row"] for r in rejected], dtype=np.int64))


CHUNK_GROUPS = 64  # annotations per task of the template process pool
_WORKER_CTX: CotContext | None = None


@contextmanager
def group_mapper(ctx: CotContext, n_groups: int):
    """A function mapping groups to their outcome lists, in order: threads for remote backends (I/O
    bound), forked processes for the stand-ins (CPU bound; `cfg.workers`), in-process otherwise."""
    remote = not (ctx.captioner.is_standin and ctx.composer.is_standin)
    if remote and ctx.cfg.concurrency > 1:
        with ThreadPoolExecutor(max_workers=ctx.cfg.concurrency, thread_name_prefix="cot") as pool:
            yield lambda groups: pool.map(lambda g: process_group(g, ctx), groups)
    elif (not remote and ctx.cfg.workers > 1 and n_groups > CHUNK_GROUPS
          and "fork" in mp.get_all_start_methods() and threading.current_thread() is threading.main_thread()):
        with mp.get_context("fork").Pool(ctx.cfg.workers, initializer=_init_worker, initargs=(ctx,)) as pool:
            def run(groups: list[list[dict]]):
                chunks = [groups[i:i + CHUNK_GROUPS] for i in range(0, len(groups), CHUNK_GROUPS)]
                for outs in pool.imap(_process_chunk, chunks):
                    yield from outs
            yield run
    else:
        yield lambda groups: (process_group(g, ctx) for g in groups)


def _init_worker(ctx: CotContext) -> None:
    global _WORKER_CTX
    _WORKER_CTX = ctx


def _process_chunk(groups: list[list[dict]]) -> list[list[tuple[dict | None, dict | None]]]:
    assert _WORKER_CTX is not None
    return [process_group(g, _WORKER_CTX) for g in groups]


# ---------------------------------------------------------------------------------------------
# Tables, stats, run description
# ---------------------------------------------------------------------------------------------
KEPT_SCHEMA = pa.schema([
    ("sample_id", pa.string()), ("ann_id", pa.int64()), ("framing", pa.string()), ("recall_skipped", pa.bool_()),
    ("recall_available", pa.bool_()),
    ("caption", pa.string()), ("identify", pa.string()), ("recall", pa.string()), ("evidence", pa.string()),
    ("decision", pa.string()), ("cot_text", pa.string()), ("action_line", pa.string()), ("target_text", pa.string()),
    ("captioner_backend", pa.string()), ("composer_backend", pa.string()), ("attempts", pa.int32()),
])
REJECTS_SCHEMA = pa.schema([("stage", pa.string()), ("ann_id", pa.int64()), ("sample_id", pa.string()),
                            ("record", pa.string()), ("reason", pa.string())])


def _table(records: list[dict], schema: pa.Schema) -> pa.Table:
    return pa.table({f.name: pa.array([r[f.name] for r in records], type=f.type) for f in schema}, schema=schema)


def kept_table(records: list[dict]) -> pa.Table:
    return _table(records, KEPT_SCHEMA)


def rejects_table(records: list[dict]) -> pa.Table:
    return _table(records, REJECTS_SCHEMA)


def shares(counter: Counter, keys: Sequence[str], n: int) -> dict[str, float]:
    return {k: (counter.get(k, 0) / n if n else 0.0) for k in keys}


def reason_class(reason: str) -> str:
    """The reason without its quoted specifics, so reasons group in the stats."""
    return re.sub(r"'[^']*'|\"[^\"]*\"|-?\d+(?:\.\d+)?", "…", reason)[:120]


def cot_stats(kept: pa.Table, rejects: pa.Table, n_in: int, captioner: Any, composer: Any) -> dict:
    """metrics/cot_stats.json: counts, framing shares, recall-skip rate, action distribution, backends."""
    n = kept.num_rows
    framing = Counter(kept.column("framing").to_pylist())
    actions = Counter(line.removeprefix("Action: ") for line in kept.column("action_line").to_pylist())
    texts = kept.column("cot_text").to_pylist()
    attempts = Counter(kept.column("attempts").to_pylist())
    tokens = [a.tokens for a in ALL_ACTIONS]
    return {
        "stage": STAGE, "records_in": int(n_in), "kept": n, "rejected": rejects.num_rows,
        "records_balance_ok": n + rejects.num_rows == n_in,
        "captioner_backend": captioner.backend_id, "captioner_is_standin": bool(captioner.is_standin),
        "composer_backend": composer.backend_id, "composer_is_standin": bool(composer.is_standin),
        "framing_shares": shares(framing, FRAMINGS, n),
        "recall_skip_rate": (sum(kept.column("recall_skipped").to_pylist()) / n) if n else 0.0,
        "recall_unavailable": n - sum(kept.column("recall_available").to_pylist()),
        "action_counts": {t: actions.get(t, 0) for t in tokens},
        "action_shares": shares(actions, tokens, n),
        "attempts_histogram": {str(k): v for k, v in sorted(attempts.items())},
        "distinct_cot_ratio": (len(set(texts)) / n) if n else 0.0,
        "mean_words": (sum(len(t.split()) for t in texts) / n) if n else 0.0,
        "reject_reasons": dict(Counter(reason_class(r) for r in rejects.column("reason").to_pylist()).most_common(20)),
    }


def git_sha() -> str:
    """HEAD of the repository holding this code (+ '-dirty' with uncommitted changes), or 'unknown'."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=here).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=10, cwd=here).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (sha or "unknown") + ("-dirty" if dirty else "")


def describe_run(cfg: CotConfig, captioner: Captioner, composer: Composer, samples_path: str, n_in: int) -> dict:
    """data/cot_run.json: what produced this cot.parquet (params, backends, models, prompts + hashes, git)."""
    return {"stage": STAGE, "samples": str(samples_path), "records_in": int(n_in), "params": asdict(cfg),
            "captioner": captioner.describe(), "composer": composer.describe(), "git_sha": git_sha(),
            "size_terms": list(SIZE_TERMS), "enclosure_terms": list(ENCLOSURE_TERMS)}


def parquet_bytes(table: pa.Table) -> bytes:
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def write_parquet(table: pa.Table, path: str | Path) -> None:
    atomic_write_bytes(path, parquet_bytes(table))


def make_backends(cfg: CotConfig, cache_dir: str | Path | None) -> tuple[Captioner, Composer]:
    """The configured captioner and composer (`template` stand-ins or `openai` chat models)."""
    if cfg.backend == "template":
        from .cot_templates import TemplateCaptioner, TemplateComposer
        return TemplateCaptioner(), TemplateComposer()
    from .cot_remote import OpenAICaptioner, OpenAIComposer, ResponseCache
    cache = ResponseCache(Path(cache_dir) / "responses.sqlite") if cache_dir else None
    return OpenAICaptioner(cfg.captioner, cache, cfg.seed), OpenAIComposer(cfg.composer, cache, cfg.seed)


def close_backends(*backends: object) -> None:
    for b in backends:
        close = getattr(b, "close", None)
        if close:
            close()


def run_cot_stage(cfg: CotConfig, samples_path: str | Path, out_path: str | Path, rejects_path: str | Path,
                  metrics_path: str | Path, run_path: str | Path, cache_dir: str | Path | None = None,
                  crop_root: str | Path | None = None, progress: bool = True) -> dict:
    """The whole stage: read samples, caption + compose + validate, write the four outputs atomically."""
    samples = read_samples(samples_path)
    captioner, composer = make_backends(cfg, cache_dir)
    try:
        result = generate_cot(samples, cfg, captioner, composer, Path(crop_root) if crop_root else None,
                              Path(samples_path).name, progress)
        result.stats["requests"] = request_counts(captioner, composer)
        run = describe_run(cfg, captioner, composer, str(samples_path), samples.num_rows)
    finally:
        close_backends(captioner, composer)
    write_parquet(result.kept, out_path)
    write_parquet(result.rejects, rejects_path)
    atomic_write_json(metrics_path, result.stats, indent=2)
    atomic_write_json(run_path, run, indent=2)
    return result.stats


def request_counts(captioner: object, composer: object) -> dict:
    """HTTP requests made (retries included) and cache hits, per role."""
    return {role: {"backend": getattr(b, "backend_id", "?"), "requests": int(getattr(b, "requests_made", 0)),
                   "cache_hits": int(getattr(b, "cache_hits", 0))}
            for role, b in (("captioner", captioner), ("composer", composer))}


# ---------------------------------------------------------------------------------------------
# Shards (the Prefect flow fans these out; annotations never straddle two shards)
# ---------------------------------------------------------------------------------------------
def shard_of(ann_ids: Sequence[int], n_shards: int) -> np.ndarray:
    return np.array([stable_int("shard", int(a)) % n_shards for a in ann_ids], dtype=np.int64)  # (N,)


def shard_paths(shard_dir: str | Path, shard: int, n_shards: int) -> tuple[Path, Path, Path]:
    stem = Path(shard_dir) / f"shard-{shard:05d}-of-{n_shards:05d}"
    return stem.with_suffix(".cot.parquet"), stem.with_suffix(".rejects.parquet"), stem.with_suffix(".stats.json")


def run_cot_shard(cfg: CotConfig, samples_path: str | Path, shard: int, n_shards: int, shard_dir: str | Path,
                  cache_dir: str | Path | None = None, crop_root: str | Path | None = None) -> Path:
    """One shard's kept / rejected tables (with the input row index, for the merge) under shard_dir."""
    samples = read_samples(samples_path)
    rows_idx = np.flatnonzero(shard_of(samples.column("ann_id").to_pylist(), n_shards) == shard)
    part = samples.take(pa.array(rows_idx, type=pa.int64()))
    cfg = replace(cfg, workers=1)  # the shard is the unit of parallelism (no fork inside a flow's threads)
    captioner, composer = make_backends(cfg, cache_dir)
    try:
        res = generate_cot(part, cfg, captioner, composer, Path(crop_root) if crop_root else None,
                           Path(samples_path).name, progress=False)
        requests = request_counts(captioner, composer)
    finally:
        close_backends(captioner, composer)
    kept_p, rej_p, stats_p = shard_paths(shard_dir, shard, n_shards)
    write_parquet(res.kept.append_column("_row", pa.array(rows_idx[res.kept_rows], type=pa.int64())), kept_p)
    write_parquet(res.rejects.append_column("_row", pa.array(rows_idx[res.rejects_rows], type=pa.int64())), rej_p)
    atomic_write_json(stats_p, {"shard": shard, "records_in": part.num_rows, "requests": requests})
    return kept_p


def merge_cot_shards(cfg: CotConfig, samples_path: str | Path, shard_dir: str | Path, n_shards: int,
                     out_path: str | Path, rejects_path: str | Path, metrics_path: str | Path,
                     run_path: str | Path) -> dict:
    """Concatenate the shards in input order and write the stage's outputs (same as run_cot_stage)."""
    n_in = pq.read_metadata(samples_path).num_rows
    kept, rej, requests = [], [], {}
    for s in range(n_shards):
        kp, rp, sp = shard_paths(shard_dir, s, n_shards)
        kept.append(pq.read_table(kp))
        rej.append(pq.read_table(rp))
        for role, c in json.loads(Path(sp).read_text())["requests"].items():
            agg = requests.setdefault(role, {"backend": c["backend"], "requests": 0, "cache_hits": 0})
            agg["requests"] += c["requests"]
            agg["cache_hits"] += c["cache_hits"]
    kept_t = _sorted_without_row(pa.concat_tables(kept)).cast(KEPT_SCHEMA)
    rej_t = _sorted_without_row(pa.concat_tables(rej)).cast(REJECTS_SCHEMA)
    captioner, composer = make_backends(cfg, None)
    stats = cot_stats(kept_t, rej_t, n_in, captioner, composer) | {"requests": requests, "shards": n_shards}
    run = describe_run(cfg, captioner, composer, str(samples_path), n_in) | {"shards": n_shards}
    close_backends(captioner, composer)
    write_parquet(kept_t, out_path)
    write_parquet(rej_t, rejects_path)
    atomic_write_json(metrics_path, stats, indent=2)
    atomic_write_json(run_path, run, indent=2)
    return stats


def _sorted_without_row(table: pa.Table) -> pa.Table:
    order = np.argsort(np.asarray(table.column("_row").to_pylist(), dtype=np.int64), kind="stable")
    return table.take(pa.array(order, type=pa.int64())).drop_columns(["_row"])

"""Offline STAND-INS for the CoT stage's two models, and their phrase banks.

  * `TemplateComposer` (backend id "template-standin") stands in for the paper's text LLM
    (Qwen3-235B-A22B-Instruct-2507): it writes the four steps from phrase banks, >= 4 phrasings
    per step and per (framing, direction, magnitude) cell, picked with the sample's RNG.
  * `TemplateCaptioner` (backend id "template-standin-captioner") stands in for the paper's VLM
    captioner (Qwen3-VL-235B-A22B-Instruct): the caption comes from metadata (category noun,
    viewpoint, scene regime) plus a colour name of the crop's mean colour inside the object's
    2D box. It does look at the crop pixels, but it recognises nothing.

Recall uses generic world-knowledge ranges per category (SIZE_RANGES, written by hand from
common knowledge, at most 2 significant digits) and never the sample's GT dimensions. A
category without an entry gets no recall sentence (recorded as recall_skipped).

Both are named as stand-ins in every output row, metrics file and run description; the real
backends are `cot.remote.OpenAICaptioner` / `OpenAIComposer`.
"""

from __future__ import annotations

import colorsys
import hashlib
import json
import random

import cv2
import numpy as np

from ...actions import Direction, Magnitude
from ...geometry.box import cuboid_corners
from ...geometry.project import corners_batch_project
from ...render import CROP_MARGIN, CropTransform
from .core import CaptionRequest, CaptionUnavailable, CotSteps, CotTarget, stable_int
from .nouns import NOUNS, noun_forms, plural_of  # noqa: F401 - re-exported


def article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"


def capitalise(s: str) -> str:
    return s[:1].upper() + s[1:]


# ---------------------------------------------------------------------------------------------
# Generic size ranges (world knowledge, not GT): "lo-hi unit adjective" per dimension.
# ---------------------------------------------------------------------------------------------
SIZE_SPEC = """
pedestrian: 1.5-1.9 m tall; 40-60 cm wide
person: 1.5-1.9 m tall; 40-60 cm wide
cyclist: 1.5-1.9 m tall; 1.6-1.8 m long
car: 4-5 m long; 1.4-1.7 m tall
van: 4.5-5.5 m long; 1.8-2.4 m tall
truck: 6-12 m long; 2.5-4 m tall
tram: 20-40 m long; 3-3.5 m tall
traffic cone: 40-90 cm tall; 25-40 cm wide
barrier: 1-3 m long; 80-120 cm tall
motorcycle: 1.8-2.3 m long; 1-1.4 m tall
bicycle: 1.6-1.9 m long; 90-120 cm tall
bus: 10-13 m long; 3-3.5 m tall
trailer: 5-15 m long; 2.5-4 m tall
books: 15-30 cm tall; 2-6 cm thick
bottle: 20-35 cm tall; 6-10 cm wide
camera: 10-15 cm wide; 6-10 cm tall
cereal box: 25-35 cm tall; 18-25 cm wide
chair: 40-60 cm wide; 80-110 cm tall
cup: 8-12 cm tall; 7-9 cm wide
laptop: 30-40 cm wide; 20-28 cm deep
shoes: 25-32 cm long; 9-12 cm tall
towel: 50-80 cm wide; 1-1.5 m long
blinds: 60-200 cm wide; 1-2 m tall
window: 60-150 cm wide; 1-1.8 m tall
lamp: 40-160 cm tall; 20-50 cm wide
shelves: 60-120 cm wide; 1-2 m tall
mirror: 40-100 cm wide; 60-150 cm tall
sink: 40-60 cm wide; 35-50 cm deep
cabinet: 40-120 cm wide; 60-200 cm tall
bathtub: 1.5-1.8 m long; 70-80 cm wide
door: 80-90 cm wide; 2-2.1 m tall
toilet: 35-45 cm wide; 70-80 cm tall
desk: 1-1.6 m wide; 70-80 cm tall
box: 20-60 cm wide; 15-50 cm tall
bookcase: 60-100 cm wide; 1.5-2 m tall
picture: 20-80 cm wide; 20-60 cm tall
table: 80-200 cm long; 70-80 cm tall
counter: 1-3 m long; 85-95 cm tall
bed: 1.9-2.1 m long; 90-180 cm wide
night stand: 40-60 cm wide; 50-70 cm tall
dresser: 80-150 cm wide; 75-110 cm tall
pillow: 40-70 cm wide; 10-20 cm thick
sofa: 1.8-2.4 m long; 80-100 cm tall
television: 80-160 cm wide; 50-90 cm tall
floor mat: 50-150 cm long; 40-90 cm wide
curtain: 1.5-2.5 m tall; 80-150 cm wide
clothes: 40-80 cm long; 30-60 cm wide
stationery: 10-30 cm long; 5-20 cm wide
refrigerator: 1.5-1.9 m tall; 60-90 cm wide
board: 60-200 cm wide; 40-120 cm tall
kitchen pan: 20-30 cm wide; 5-10 cm deep
bin: 30-60 cm tall; 25-40 cm wide
stove: 60-90 cm wide; 85-95 cm tall
microwave: 45-55 cm wide; 25-35 cm tall
plates: 20-28 cm wide; 2-10 cm tall
bowl: 12-25 cm wide; 5-10 cm tall
oven: 55-90 cm wide; 55-90 cm tall
vase: 15-50 cm tall; 10-25 cm wide
faucet: 15-30 cm tall; 15-25 cm long
tissues: 20-25 cm long; 10-12 cm wide
machine: 55-70 cm wide; 80-90 cm tall
printer: 35-50 cm wide; 20-40 cm tall
monitor: 45-70 cm wide; 30-50 cm tall
podium: 50-80 cm wide; 1-1.2 m tall
cart: 50-100 cm long; 80-110 cm tall
projector: 25-35 cm wide; 8-15 cm tall
electronics: 10-40 cm wide; 5-30 cm tall
computer: 15-25 cm wide; 35-50 cm tall
air conditioner: 60-100 cm wide; 25-40 cm tall
drawers: 40-100 cm wide; 50-120 cm tall
coffee maker: 20-30 cm wide; 30-40 cm tall
toaster: 25-35 cm wide; 18-22 cm tall
potted plant: 30-150 cm tall; 20-60 cm wide
painting: 30-120 cm wide; 30-90 cm tall
bag: 30-50 cm wide; 20-50 cm tall
tray: 30-50 cm long; 2-5 cm tall
keyboard: 40-45 cm wide; 12-16 cm deep
blanket: 1.5-2.2 m long; 1.2-2 m wide
rack: 50-150 cm wide; 1-2 m tall
phone: 13-16 cm long; 6-8 cm wide
mouse: 10-12 cm long; 6-7 cm wide
fire extinguisher: 40-60 cm tall; 12-18 cm wide
toys: 10-40 cm long; 10-30 cm tall
ladder: 1-3 m tall; 40-60 cm wide
fan: 40-130 cm tall; 30-50 cm wide
glass: 8-15 cm tall; 6-9 cm wide
clock: 20-40 cm wide; 20-40 cm tall
toilet paper: 10-12 cm tall; 10-12 cm wide
closet: 1-2 m wide; 2-2.4 m tall
fume hood: 1.2-1.8 m wide; 2-2.4 m tall
utensils: 15-25 cm long; 2-5 cm wide
soundsystem: 20-60 cm wide; 20-100 cm tall
fire place: 1-1.5 m wide; 80-120 cm tall
fireplace: 1-1.5 m wide; 80-120 cm tall
shower curtain: 1.8-2 m wide; 1.8-2 m tall
remote: 15-20 cm long; 4-6 cm wide
pen: 13-15 cm long; 1-2 cm wide
"""


def parse_size_spec(spec: str) -> dict[str, tuple[tuple[str, str, str, str], ...]]:
    """{category: ((lo, hi, unit, adjective), ...)} from SIZE_SPEC lines."""
    table = {}
    for line in spec.strip().splitlines():
        name, dims = line.split(":", 1)
        entries = []
        for part in dims.split(";"):
            rng, unit, adj = part.split()
            lo, hi = rng.split("-")
            entries.append((lo, hi, unit, adj))
        table[name.strip()] = tuple(entries)
    return table


SIZE_RANGES = parse_size_spec(SIZE_SPEC)
UNIT_NAMES = {"m": ("metres", "meters", "m"), "cm": ("centimetres", "centimeters", "cm")}
RANGE_FORMATS = (
    "{lo} to {hi} {unit} {adj}",
    "{lo}–{hi} {unit} {adj}",
    "{lo}-{hi} {unit} {adj}",
    "{lo} to {hi} {unit} {adj}",
)

# ---------------------------------------------------------------------------------------------
# Phrase banks. {cap}: the caption; {noun}: singular phrase; {a_noun}: with article;
# {plural}; {ranges}; {adv}: intensity adverb; {a_mag}: 'a small' / 'an intermediate' ...
# ---------------------------------------------------------------------------------------------
IDENTIFY = (
    "The object in this crop is {cap}.",
    "This crop shows {cap}.",
    "I can see {cap}.",
    "The target object is {cap}.",
    "Here the object of interest is {cap}.",
    "The crop is centred on {cap}.",
    "{Cap}.",
)
RECALL = (
    "{Plural} typically measure around {ranges}.",
    "From general knowledge, {a_noun} is usually about {ranges}.",
    "A typical {noun} is roughly {ranges}.",
    "{Plural} tend to be approximately {ranges}.",
    "As a rule of thumb, {plural} are some {ranges}.",
    "World knowledge puts {a_noun} at around {ranges}.",
)

# Evidence by (cue, direction). CLOSER = the box is too far: the wireframe looks too small / the
# object protrudes in front of it. FARTHER = too close: too large / encloses loosely.
EVIDENCE = {
    ("size", Direction.CLOSER): (
        "The wireframe is {adv} smaller than the outline of the {noun}.",
        "Compared with the {noun}, the projected box looks {adv} smaller.",
        "The {noun} appears {adv} larger than the green wireframe drawn over it.",
        "The projection of the box is {adv} undersized relative to the {noun} in the image.",
        "Next to the visible extent of the {noun}, the wireframe comes out {adv} too small.",
    ),
    ("size", Direction.FARTHER): (
        "The wireframe is {adv} larger than the outline of the {noun}.",
        "Compared with the {noun}, the projected box looks {adv} bigger.",
        "The {noun} appears {adv} smaller than the green wireframe drawn over it.",
        "The projection of the box is {adv} oversized relative to the {noun} in the image.",
        "Next to the visible extent of the {noun}, the wireframe comes out {adv} too large.",
    ),
    ("size", Direction.OK): (
        "The wireframe matches the outline of the {noun} in scale, neither smaller nor larger.",
        "The projected box and the {noun} have the same apparent size.",
        "The scale of the wireframe agrees with the {noun}: it looks neither too big nor too small.",
        "Relative to the {noun}, the projection of the box is sized just right.",
        "The wireframe is neither larger nor smaller than the silhouette of the {noun}.",
    ),
    ("enclosure", Direction.CLOSER): (
        "The near surface of the {noun} protrudes {adv} in front of the near face of the wireframe.",
        "The wireframe fails to enclose the {noun}: its front sticks out {adv} past the near face of the box.",
        "Part of the {noun} pokes out {adv} beyond the wireframe on the camera side.",
        "The box does not contain the whole {noun}; its nearest side juts {adv} out of the wireframe.",
        "The {noun} extends {adv} past the front face of the wireframe instead of sitting within it.",
    ),
    ("enclosure", Direction.FARTHER): (
        "The wireframe encloses the {noun} {adv} loosely, leaving empty volume between them.",
        "The box wraps the {noun} {adv} loosely, with unused space around the object.",
        "The {noun} sits inside the wireframe with a {adv} loose fit and a gap to the near face.",
        "The faces of the wireframe hang {adv} loosely around the {noun}, enclosing extra empty volume.",
        "The {noun} does not fill the box; the wireframe contains it {adv} loosely, with empty room left over.",
    ),
    ("enclosure", Direction.OK): (
        "The wireframe encloses the {noun} snugly: nothing protrudes and no empty volume is left.",
        "The {noun} fits tightly inside the box, touching its faces without sticking out.",
        "The box contains the whole {noun} with no gap and no part poking out.",
        "Every surface of the {noun} sits flush within the wireframe, neither protruding nor leaving slack.",
        "The wireframe hugs the {noun} closely on all sides.",
    ),
}
# Intensity adverbs by (cue, direction) and magnitude, >= 4 each.
INTENSITY = {
    ("size", Magnitude.SMALL): ("slightly", "a little", "marginally", "a touch"),
    ("size", Magnitude.MEDIUM): ("noticeably", "clearly", "visibly", "distinctly"),
    ("size", Magnitude.LARGE): ("dramatically", "considerably", "strikingly", "substantially"),
    ("enclosure-out", Magnitude.SMALL): ("slightly", "a little", "marginally", "a bit"),
    ("enclosure-out", Magnitude.MEDIUM): ("noticeably", "clearly", "visibly", "distinctly"),
    ("enclosure-out", Magnitude.LARGE): ("well", "dramatically", "substantially", "conspicuously"),
    ("enclosure-loose", Magnitude.SMALL): ("slightly", "a bit", "somewhat", "mildly"),
    ("enclosure-loose", Magnitude.MEDIUM): ("noticeably", "clearly", "visibly", "distinctly"),
    ("enclosure-loose", Magnitude.LARGE): ("very", "extremely", "conspicuously", "excessively"),
}
MIXED = (
    "{a} {b}",
    "{a} At the same time, {b_l}",
    "{a} In addition, {b_l}",
    "{a} Consistently, {b_l}",
    "{b} {a}",
    "{b} Likewise, {a_l}",
)
DECISION = {
    Direction.CLOSER: (
        "This indicates the box is too far from the camera, requiring a closer correction by {a_mag} step.",
        "So the box sits too far away and should move closer to the camera by {a_mag} step.",
        "The box is therefore placed too deep, and {a_mag} step closer fixes it.",
        "Hence the box lies too far from the camera and needs {a_mag} move toward the camera.",
        "The depth is overestimated, so the box should come closer by {a_mag} step.",
    ),
    Direction.FARTHER: (
        "This indicates the box is too close to the camera, requiring a farther correction by {a_mag} step.",
        "So the box sits too near the camera and should move farther away by {a_mag} step.",
        "The box is therefore placed too shallow, and {a_mag} step farther back fixes it.",
        "Hence the box lies too close to the camera and needs {a_mag} push away from the camera.",
        "The depth is underestimated, so the box should go farther by {a_mag} step.",
    ),
    Direction.OK: (
        "This indicates the box is already at the right depth, so no correction is needed.",
        "The box sits at the correct depth and should stay where it is.",
        "Therefore the depth is right and the box needs no adjustment.",
        "The placement is accurate, so the box keeps its current depth.",
        "No depth change is required: the box is well placed.",
    ),
}
MAGNITUDE_WORDS = {
    Magnitude.SMALL: ("small", "slight", "minor", "modest"),
    Magnitude.MEDIUM: ("medium", "moderate", "intermediate"),
    Magnitude.LARGE: ("large", "big", "major", "substantial"),
}
SCENE_PHRASES = {
    "street": ("on a street", "in street traffic", "on the road", "by the roadside"),
    "indoor": ("in a room", "in an indoor scene", "in a home interior", "in an indoor space"),
    "tabletop": ("on a tabletop", "on a table", "on a desk surface", "on a countertop"),
}


def banks_hash() -> str:
    """sha256 of every phrase bank and table: recorded in the run description."""
    blob = json.dumps(
        [
            IDENTIFY,
            RECALL,
            {f"{k[0]}:{k[1].name}": v for k, v in EVIDENCE.items()},
            {f"{k[0]}:{k[1].name}": v for k, v in INTENSITY.items()},
            MIXED,
            {k.name: v for k, v in DECISION.items()},
            {k.name: v for k, v in MAGNITUDE_WORDS.items()},
            SCENE_PHRASES,
            SIZE_SPEC,
            NOUNS,
            RANGE_FORMATS,
        ],
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# The composer stand-in
# ---------------------------------------------------------------------------------------------
def names_object(caption: str, category: str) -> bool:
    singular, plural = noun_forms(category)
    low = f" {caption.lower()} "
    return any(f" {n.lower()}" in low for n in (category, singular, plural))


def identify_step(target: CotTarget, rng: random.Random) -> str:
    singular, _ = noun_forms(target.category)
    cap = (
        target.caption
        if names_object(target.caption, target.category)
        else f"{article(singular)} {singular}, {target.caption}"
    )
    return rng.choice(IDENTIFY).format(cap=cap, Cap=capitalise(cap))


def format_range(entry: tuple[str, str, str, str], rng: random.Random) -> str:
    lo, hi, unit, adj = entry
    return rng.choice(RANGE_FORMATS).format(lo=lo, hi=hi, unit=rng.choice(UNIT_NAMES[unit]), adj=adj)


def recall_step(category: str, rng: random.Random) -> str:
    """A generic range for the category ('' when the table has none). Never reads the GT box."""
    entries = SIZE_RANGES.get(category)
    if not entries:
        return ""
    singular, plural = noun_forms(category)
    picked = entries if rng.random() < 0.6 else (rng.choice(entries),)
    ranges = " and ".join(format_range(e, rng) for e in picked)
    return rng.choice(RECALL).format(
        Plural=capitalise(plural), plural=plural, noun=singular, a_noun=f"{article(singular)} {singular}", ranges=ranges
    )


def cue_sentence(cue: str, action_dir: Direction, magnitude: Magnitude, noun: str, rng: random.Random) -> str:
    template = rng.choice(EVIDENCE[(cue, action_dir)])
    if action_dir is Direction.OK:
        return template.format(noun=noun)
    key = "size" if cue == "size" else "enclosure-out" if action_dir is Direction.CLOSER else "enclosure-loose"
    return template.format(noun=noun, adv=rng.choice(INTENSITY[(key, magnitude)]))


def evidence_step(target: CotTarget, rng: random.Random) -> str:
    noun, _ = noun_forms(target.category)
    d, m = target.action.direction, target.action.magnitude
    if target.framing != "mixed":
        return cue_sentence(target.framing, d, m, noun, rng)
    a, b = cue_sentence("size", d, m, noun, rng), cue_sentence("enclosure", d, m, noun, rng)
    lower = lambda s: s[:1].lower() + s[1:]  # noqa: E731
    return rng.choice(MIXED).format(a=a, b=b, a_l=lower(a), b_l=lower(b))


def decision_step(target: CotTarget, rng: random.Random) -> str:
    d, m = target.action.direction, target.action.magnitude
    if d is Direction.OK:
        return rng.choice(DECISION[d])
    word = rng.choice(MAGNITUDE_WORDS[m])
    return rng.choice(DECISION[d]).format(a_mag=f"{article(word)} {word}")


class TemplateComposer:
    """STAND-IN for the text-LLM composer: phrase banks instead of a language model."""

    backend_id = "template-standin"
    is_standin = True
    requests_made = 0
    cache_hits = 0

    def can_recall(self, category: str) -> bool:
        return category in SIZE_RANGES

    def compose(self, target: CotTarget, attempt: int, feedback: str, rng: random.Random) -> CotSteps:
        recall = "" if target.recall_skipped else recall_step(target.category, rng)
        return CotSteps(identify_step(target, rng), recall, evidence_step(target, rng), decision_step(target, rng))

    def describe(self) -> dict:
        return {
            "backend": self.backend_id,
            "is_standin": True,
            "model": None,
            "stands_in_for": "text LLM composer (paper: Qwen3-235B-A22B-Instruct-2507)",
            "how": "phrase banks per step x framing x direction x magnitude, picked by the per-sample RNG; "
            "recall ranges from a per-category world-knowledge table (never the GT)",
            "templates_hash": banks_hash(),
        }


# ---------------------------------------------------------------------------------------------
# The captioner stand-in
# ---------------------------------------------------------------------------------------------
def colour_name(rgb: np.ndarray) -> str:
    """A basic colour name of an RGB mean (0..255) by hue / saturation / value bins."""
    h, s, v = colorsys.rgb_to_hsv(*(float(c) / 255.0 for c in rgb))
    hue = h * 360.0
    if v < 0.18:
        return "black"
    if s < 0.16:
        return "white" if v > 0.82 else "light grey" if v > 0.6 else "grey" if v > 0.35 else "dark grey"
    if s < 0.35 and v > 0.7 and 20 <= hue < 60:
        return "beige"
    if hue < 12 or hue >= 345:
        return "red"
    if hue < 45:
        return "brown" if v < 0.6 else "orange"
    if hue < 70:
        return "olive" if v < 0.5 else "yellow"
    if hue < 165:
        return "green"
    if hue < 200:
        return "teal"
    if hue < 255:
        return "blue"
    if hue < 290:
        return "purple"
    return "pink" if v > 0.6 else "purple"


def object_region(req: CaptionRequest, size_px: int) -> tuple[int, int, int, int]:
    """The object's 2D box in crop pixels (of a crop decoded at size_px): the crop is centred on it
    with a CROP_MARGIN margin, so its longer side spans size / margin; the aspect ratio comes from
    the projected cuboid (invariant to a depth shift along the ray, to first order)."""
    side, c = size_px / CROP_MARGIN, size_px / 2.0
    corners = cuboid_corners(req.center_cam, req.dimensions, req.R_cam)[0]  # (8, 3)
    aspect = 1.0
    if np.all(corners[:, 2] > 1e-3):
        uv = corners_batch_project(corners[None], CropTransform.from_dict(req.crop).matrix @ req.K)[0]  # (8, 2)
        w, h = uv.max(0) - uv.min(0)
        if w > 0 and h > 0 and np.isfinite(w / h):
            aspect = float(np.clip(w / h, 0.2, 5.0))
    w, h = (side, side / aspect) if aspect >= 1 else (side * aspect, side)
    x1, y1 = int(max(0, round(c - w / 2))), int(max(0, round(c - h / 2)))
    return x1, y1, int(min(size_px, round(c + w / 2))), int(min(size_px, round(c + h / 2)))


def mean_colour(crop_rgb: np.ndarray, region: tuple[int, int, int, int]) -> np.ndarray:
    """Mean RGB (3,) of the crop inside region (x1, y1, x2, y2)."""
    x1, y1, x2, y2 = region
    patch = crop_rgb[y1 : max(y2, y1 + 1), x1 : max(x2, x1 + 1)]  # (h, w, 3)
    return np.asarray(cv2.mean(patch)[:3])  # (3,)


def read_crop_rgb(path, reduce: int = 8) -> np.ndarray:
    """The crop as RGB, decoded at 1/reduce scale (JPEG DCT scaling: a mean colour needs no more,
    and it is several times faster than a full decode)."""
    flag = {
        1: cv2.IMREAD_COLOR,
        2: cv2.IMREAD_REDUCED_COLOR_2,
        4: cv2.IMREAD_REDUCED_COLOR_4,
        8: cv2.IMREAD_REDUCED_COLOR_8,
    }[reduce]
    img = cv2.imread(str(path), flag)
    if img is None:
        raise CaptionUnavailable(f"crop {path} is missing or not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # (S / reduce, S / reduce, 3)


class TemplateCaptioner:
    """STAND-IN for the VLM captioner: '<colour> <noun> <viewpoint> <scene>' from metadata + crop colour."""

    backend_id = "template-standin-captioner"
    is_standin = True
    requests_made = 0
    cache_hits = 0

    def caption(self, req: CaptionRequest, attempt: int, feedback: str) -> str:
        crop = read_crop_rgb(req.crop_path)  # (S/8, S/8, 3)
        colour = colour_name(mean_colour(crop, object_region(req, crop.shape[0])))
        noun, _ = noun_forms(req.category)
        phrases = SCENE_PHRASES[req.scene]
        scene = phrases[stable_int("scene", req.ann_id, attempt) % len(phrases)]
        return f"{article(colour)} {colour} {noun} {req.viewpoint} {scene}"

    def describe(self) -> dict:
        return {
            "backend": self.backend_id,
            "is_standin": True,
            "model": None,
            "stands_in_for": "VLM captioner (paper: Qwen3-VL-235B-A22B-Instruct)",
            "how": "category noun + colour name of the crop's mean colour inside the object's 2D box + "
            "viewpoint from the box's elevation/heading + scene regime from the dataset name",
            "templates_hash": banks_hash(),
        }

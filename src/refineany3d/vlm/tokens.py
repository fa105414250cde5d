"""Action tokens in the VLM's vocabulary: schemes, adding them as single special tokens, initialising
their rows (paper §3.2, App. Tab. "Action-token vocabulary", ablation "Action-token vocabulary /
initialization").

Schemes (`TokenScheme`):
    factored  the paper's default: 3 direction + 3 magnitude tokens, `<depth_ok>` alone
    joint     ablation: one special token per action (7 tokens)
    plain     ablation: no new tokens, the action verbalised in plain text and parsed back

`add_action_tokens` adds the scheme's tokens as special tokens (each a single id) and grows the
embedding matrices only when an id falls outside them: the real Qwen3-VL pads its vocabulary
(151936 rows for ~151.7 k tokenizer ids), so the new ids usually land inside the padding and
`resize_token_embeddings(len(tokenizer))` would *shrink* the matrices. Each new row of
`embed_tokens` and, when untied, of `lm_head` is initialised from the frozen base: `semantic`
= the mean of the init phrase's sub-token rows, `anchor` = the mean of one word's rows ("depth")
for every token, `random` = N(0, std of the existing rows), seeded.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from ..actions import ACTION_TOKENS, ALL_ACTIONS, Action, Direction, Magnitude

TOKEN_INITS = ("semantic", "random", "anchor")
END_OF_TURN = "<|im_end|>"

FACTORED_PHRASES = {
    "<depth_closer>": "move closer to camera",
    "<depth_ok>": "no depth correction needed",
    "<depth_farther>": "move farther from camera",
    "<step_small>": "small step size",
    "<step_medium>": "medium step size",
    "<step_large>": "large step size",
}
MEANINGS = {
    "<depth_closer>": "move box towards camera (decrease centre z)",
    "<depth_ok>": "no correction needed",
    "<depth_farther>": "move box away from camera (increase centre z)",
    "<step_small>": "apply 0.20 x s_obj m (midpoint of [0.10, 0.30))",
    "<step_medium>": "apply 0.55 x s_obj m (midpoint of [0.30, 0.80))",
    "<step_large>": "apply 1.10 x s_obj m (representative for [0.80, inf))",
}
_DIR_WORD = {Direction.CLOSER: "closer", Direction.FARTHER: "farther"}
_MAG_WORD = {Magnitude.SMALL: "small", Magnitude.MEDIUM: "medium", Magnitude.LARGE: "large"}


def joint_token(action: Action) -> str:
    """'<act_closer_small>' ... '<act_ok>' (the joint-token ablation)."""
    if action.direction is Direction.OK:
        return "<act_ok>"
    return f"<act_{_DIR_WORD[action.direction]}_{_MAG_WORD[action.magnitude]}>"


def plain_text(action: Action) -> str:
    """'closer, medium step' / 'depth ok' (the plain-text ablation)."""
    if action.direction is Direction.OK:
        return "depth ok"
    return f"{_DIR_WORD[action.direction]}, {_MAG_WORD[action.magnitude]} step"


@dataclass(frozen=True)
class TokenScheme:
    """How an action is written after 'Action: ' and which new special tokens that needs."""

    name: str
    tokens: tuple[str, ...]
    phrases: dict[str, str] = field(default_factory=dict)  # token -> semantic-init phrase
    instruction: str = ""
    actions: tuple[Action, ...] = ALL_ACTIONS

    def action_text(self, action: Action) -> str:
        if self.name == "factored":
            return action.tokens
        if self.name == "joint":
            return joint_token(action)
        return plain_text(action)

    def action_line(self, action: Action) -> str:
        """The canonical last line; for `factored` it equals refineany3d.actions.action_line."""
        return f"Action: {self.action_text(action)}"

    def parse(self, text: str) -> Action:
        """The action of the last 'Action:' line; ValueError when absent or not one of the 7."""
        lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip().startswith("Action:")]
        if not lines:
            raise ValueError("no 'Action:' line in the answer")
        body = re.sub(r"\s+", " ", lines[-1][len("Action:") :]).strip().lower()
        for a in self.actions:
            want = self.action_text(a).lower()
            if body == want or body.replace(" ", "") == want.replace(" ", ""):
                return a
        raise ValueError(f"invalid action line {lines[-1]!r} for the {self.name} scheme")


def find_action(scheme: TokenScheme, text: str) -> Action:
    """The action of a generated text as the constrained decoder reads it: the first direction
    (or joint) token and, after a closer/farther token, the following magnitude token; the plain
    scheme parses its last Action line. ValueError when there is none."""
    if scheme.name == "plain":
        return scheme.parse(text)
    if scheme.name == "joint":
        hits = [(text.find(joint_token(a)), a) for a in scheme.actions if joint_token(a) in text]
        if not hits:
            raise ValueError("no joint action token in the answer")
        return min(hits, key=lambda h: h[0])[1]
    m = re.search(r"<depth_(closer|ok|farther)>", text)
    if m is None:
        raise ValueError("no direction token in the answer")
    direction = {"closer": Direction.CLOSER, "ok": Direction.OK, "farther": Direction.FARTHER}[m.group(1)]
    if direction is Direction.OK:
        return Action(Direction.OK)
    mag = re.match(r"\s*<step_(small|medium|large)>", text[m.end() :])
    if mag is None:
        raise ValueError(f"{m.group(0)} is not followed by a step token")
    sizes = {"small": Magnitude.SMALL, "medium": Magnitude.MEDIUM, "large": Magnitude.LARGE}
    return Action(direction, sizes[mag.group(1)])


_BASE_INSTRUCTION = (
    "The green wireframe is a 3D bounding box projected onto the image for the object in the "
    "centre. Judge whether the box's depth is right by comparing the wireframe with the object: "
    "reason step by step, then end with one line 'Action: ' followed by "
)
SCHEMES = {
    "factored": TokenScheme(
        "factored",
        ACTION_TOKENS,
        FACTORED_PHRASES,
        _BASE_INSTRUCTION + "a direction token (<depth_closer>, <depth_ok> or <depth_farther>) and, unless the depth "
        "is ok, a step token (<step_small>, <step_medium> or <step_large>).",
    ),
    "joint": TokenScheme(
        "joint",
        tuple(joint_token(a) for a in ALL_ACTIONS),
        {
            joint_token(a): (
                FACTORED_PHRASES[a.direction.token]
                if a.direction is Direction.OK
                else f"{FACTORED_PHRASES[a.direction.token]} {FACTORED_PHRASES[a.magnitude.token]}"
            )
            for a in ALL_ACTIONS
        },
        _BASE_INSTRUCTION + "one action token: " + ", ".join(joint_token(a) for a in ALL_ACTIONS) + ".",
    ),
    "plain": TokenScheme(
        "plain",
        (),
        {},
        _BASE_INSTRUCTION + "the action in words: 'closer' or 'farther' with 'small step', 'medium step' or "
        "'large step', or 'depth ok'.",
    ),
}


def get_scheme(name: str) -> TokenScheme:
    if name not in SCHEMES:
        raise ValueError(f"unknown token scheme {name!r}; known: {sorted(SCHEMES)}")
    return SCHEMES[name]


@dataclass(frozen=True)
class ActionVocab:
    """The token ids the decoder and parser need, resolved against one tokenizer."""

    scheme: str
    end_id: int
    dir_ids: tuple[int, ...] = ()  # closer, ok, farther (factored)
    mag_ids: tuple[int, ...] = ()  # small, medium, large (factored)
    joint_ids: tuple[int, ...] = ()  # ALL_ACTIONS order (joint)

    @property
    def new_ids(self) -> tuple[int, ...]:
        return self.dir_ids + self.mag_ids + self.joint_ids

    @property
    def ok_id(self) -> int:
        return self.dir_ids[1]

    def action_from_ids(self, ids: Sequence[int]) -> Action:
        """The action named by the generated ids (first direction/joint token, then a magnitude)."""
        ids = list(ids)
        if self.scheme == "joint":
            for t in ids:
                if t in self.joint_ids:
                    return ALL_ACTIONS[self.joint_ids.index(t)]
            raise ValueError("no joint action token in the generated ids")
        dirs = [i for i, t in enumerate(ids) if t in self.dir_ids]
        if not dirs:
            raise ValueError("no direction token in the generated ids")
        direction = (Direction.CLOSER, Direction.OK, Direction.FARTHER)[self.dir_ids.index(ids[dirs[0]])]
        if direction is Direction.OK:
            return Action(Direction.OK)
        mags = [t for t in ids[dirs[0] + 1 :] if t in self.mag_ids]
        if not mags:
            raise ValueError("direction token without a magnitude token")
        return Action(direction, Magnitude(self.mag_ids.index(mags[0])))


def single_id(tokenizer, token: str) -> int:
    """The token's id, checked to be one token when encoded (and not the unknown token)."""
    ids = tokenizer.encode(token, add_special_tokens=False)
    tid = tokenizer.convert_tokens_to_ids(token)
    if ids != [tid] or tid is None or (tokenizer.unk_token_id is not None and tid == tokenizer.unk_token_id):
        raise ValueError(f"token {token!r} is not a single id in this tokenizer (encodes to {ids})")
    return int(tid)


def resolve_vocab(tokenizer, scheme: TokenScheme) -> ActionVocab:
    """ActionVocab of a tokenizer that already holds the scheme's tokens."""
    end_id = single_id(tokenizer, END_OF_TURN)
    ids = tuple(single_id(tokenizer, t) for t in scheme.tokens)
    if scheme.name == "factored":
        return ActionVocab("factored", end_id, dir_ids=ids[:3], mag_ids=ids[3:])
    if scheme.name == "joint":
        return ActionVocab("joint", end_id, joint_ids=ids)
    return ActionVocab("plain", end_id)


def add_action_tokens(
    model, tokenizer, scheme: TokenScheme, init: str = "semantic", seed: int = 0, anchor_word: str = "depth"
) -> dict:
    """Add the scheme's tokens (single special ids), grow the matrices if needed, initialise the rows.

    Returns a description: ids, rows before/after, whether the matrices were resized, the
    sub-token ids each row was initialised from.
    """
    if init not in TOKEN_INITS:
        raise ValueError(f"token init must be one of {TOKEN_INITS}, got {init!r}")
    if not scheme.tokens:
        return {"scheme": scheme.name, "tokens": [], "ids": [], "resized": False, "init": "none"}
    present = [t for t in scheme.tokens if t in tokenizer.get_vocab()]
    if present:
        raise ValueError(
            f"tokens {present} are already in the tokenizer: add_action_tokens runs once, " "on the base model"
        )
    sources = init_sources(tokenizer, scheme, init, anchor_word)  # token -> sub-token ids (before adding)
    tokenizer.add_special_tokens({"extra_special_tokens": list(scheme.tokens)}, replace_extra_special_tokens=False)
    ids = [single_id(tokenizer, t) for t in scheme.tokens]
    rows_before = model.get_input_embeddings().weight.shape[0]
    resized = grow_embeddings(model, max(ids) + 1)
    init_rows(model, ids, [sources.get(t) for t in scheme.tokens], seed)
    return {
        "scheme": scheme.name,
        "tokens": list(scheme.tokens),
        "ids": ids,
        "init": init,
        "init_sources": {t: sources.get(t) for t in scheme.tokens},
        "rows_before": rows_before,
        "rows_after": model.get_input_embeddings().weight.shape[0],
        "resized": resized,
        "tied": embeddings_tied(model),
    }


def init_sources(tokenizer, scheme: TokenScheme, init: str, anchor_word: str) -> dict[str, list[int]]:
    """token -> the base sub-token ids whose rows are averaged (empty dict for random init)."""
    if init == "random":
        return {}
    if init == "anchor":
        anchor = tokenizer.encode(anchor_word, add_special_tokens=False)
        return {t: anchor for t in scheme.tokens}
    return {t: tokenizer.encode(scheme.phrases[t], add_special_tokens=False) for t in scheme.tokens}


def grow_embeddings(model, n_rows: int) -> bool:
    """Grow embed_tokens / lm_head to hold n_rows ids (padded to 64); never shrink. True if resized."""
    have = model.get_input_embeddings().weight.shape[0]
    if n_rows <= have:
        return False
    model.resize_token_embeddings(n_rows, pad_to_multiple_of=64, mean_resizing=False)
    return True


def embeddings_tied(model) -> bool:
    out = model.get_output_embeddings()
    return out is not None and out.weight is model.get_input_embeddings().weight


@torch.no_grad()
def init_rows(model, ids: list[int], sources: list[list[int] | None], seed: int) -> None:
    """Set each new row of embed_tokens (and untied lm_head) from its sources, else random."""
    mats = [model.get_input_embeddings().weight]
    if not embeddings_tied(model) and model.get_output_embeddings() is not None:
        mats.append(model.get_output_embeddings().weight)
    gen = torch.Generator().manual_seed(seed)
    for w in mats:  # (V, H)
        old = torch.ones(w.shape[0], dtype=torch.bool)
        old[ids] = False
        rows = old.nonzero()[:, 0]
        rows = rows[torch.linspace(0, len(rows) - 1, min(len(rows), 8192)).long()]  # a sample is enough for a std
        std = float(w[rows].float().std())
        for tid, src in zip(ids, sources):
            if src:
                w[tid] = w[src].float().mean(0).to(w.dtype)
            else:
                w[tid] = (torch.randn(w.shape[1], generator=gen) * std).to(w.dtype)

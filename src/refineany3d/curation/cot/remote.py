"""The CoT stage's real backends: two OpenAI-compatible chat models (paper: Qwen3-VL-235B-A22B-
Instruct captions the crop, Qwen3-235B-A22B-Instruct-2507 composes the CoT).

What a user runs:

    vllm serve Qwen/Qwen3-VL-235B-A22B-Instruct --port 8001 ...   # captioner
    vllm serve Qwen/Qwen3-235B-A22B-Instruct-2507 --port 8002 ... # composer
    export REFINEANY3D_API_KEY=...                                # only if the servers want one
    dvc exp run -S cot.backend=openai -S cot.captioner.base_url=http://HOST:8001/v1 \
                -S cot.composer.base_url=http://HOST:8002/v1

* Captioner: the crop file goes as a base64 `image_url` data URL next to CAPTION_PROMPT; one
  caption per crop (all 9 samples of an annotation share it), keyed by the annotation.
* Composer: COMPOSER_SYSTEM states the rules; the user message states this sample's framing,
  recall flag and decision in words and repeats the metadata as one `Sample: {json}` line. The
  answer is a JSON object {identify, recall, evidence, decision}. The composer is never told the
  GT box's dimensions or depth, so its Recall cannot echo the GT. A regeneration appends the
  validator's reason to the prompt.
* `ChatClient`: httpx with a timeout, retries with exponential backoff on timeouts, connection
  errors and 408/409/425/429/5xx (`BackendUnavailable` after the last; other 4xx raise
  `BackendConfigError` at once), and a response cache on disk (refineany3d.io.responses, the
  judges' store too) keyed by (key = sample or annotation id, model, sha256 of the request
  body): a rerun asks nothing
  twice, and a regeneration (different prompt) is a new entry. The API key is read from the
  environment variable the config names, sent only as a header, never logged or stored.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import os
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx

from ...config import CotEndpointConfig
from ...io.responses import ResponseCache
from .core import (
    ENCLOSURE_TERMS,
    MAX_CAPTION_WORDS,
    SIZE_TERMS,
    BadAnswer,
    CaptionRequest,
    CaptionUnavailable,
    CotSteps,
    CotTarget,
    stable_int,
)

log = logging.getLogger(__name__)
RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})
MAX_BACKOFF_S = 60.0


class BackendUnavailable(RuntimeError):
    """No answer after every retry (the stage fails; a Prefect retry of the shard asks again)."""


class BackendConfigError(RuntimeError):
    """The server refused the request in a way a retry cannot fix (wrong model, bad request, auth)."""


def body_hash(body: dict) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class ChatClient:
    """POST /chat/completions with timeout, retries + backoff and the disk cache."""

    def __init__(self, endpoint: CotEndpointConfig, cache: ResponseCache | None) -> None:
        self.endpoint, self.cache = endpoint, cache
        self.base_url = endpoint.base_url.rstrip("/")
        key = os.environ.get(endpoint.api_key_env) if endpoint.api_key_env else None
        self._has_key = bool(key)
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=httpx.Timeout(endpoint.timeout_s))
        self._count_lock = threading.Lock()
        self.requests_made = 0
        self.cache_hits = 0

    def __repr__(self) -> str:
        return (
            f"ChatClient({self.base_url!r}, model={self.endpoint.model!r}, api_key={'***' if self._has_key else None})"
        )

    def close(self) -> None:
        self._http.close()

    def complete(self, key: str, body: dict) -> str:
        """The answer text for this request body, from the cache when it was asked before (cache
        key: sha256 of the caller's key, the model and the request body's hash)."""
        h = body_hash(body)
        ck = hashlib.sha256(json.dumps([key, self.endpoint.model, h]).encode()).hexdigest()
        if self.cache is not None:
            hit = self.cache.get(ck)
            if hit is not None:
                with self._count_lock:
                    self.cache_hits += 1
                return hit["content"]
        content = self.post_with_retries(body)
        if self.cache is not None:
            stamp = datetime.now(UTC).isoformat(timespec="seconds")
            self.cache.put(ck, {"model": self.endpoint.model, "prompt_hash": h, "content": content, "created": stamp})
        return content

    def post_with_retries(self, body: dict) -> str:
        last = ""
        for attempt in range(self.endpoint.max_retries + 1):
            if attempt:
                delay = min(self.endpoint.backoff_s * 2 ** (attempt - 1), MAX_BACKOFF_S)
                log.info("%s: try %d failed (%s); retrying in %.2f s", self.base_url, attempt, last, delay)
                time.sleep(delay)
            try:
                return self.post_once(body)
            except _Transient as exc:
                last = str(exc)
        raise BackendUnavailable(
            f"{self.base_url}/chat/completions: no answer after " f"{self.endpoint.max_retries + 1} tries, last: {last}"
        )

    def post_once(self, body: dict) -> str:
        with self._count_lock:
            self.requests_made += 1
        try:
            resp = self._http.post("/chat/completions", json=body)
        except httpx.TimeoutException:
            raise _Transient(f"timeout after {self.endpoint.timeout_s:g} s") from None
        except httpx.TransportError as exc:
            raise _Transient(f"{type(exc).__name__}: {exc}") from None
        if resp.status_code in RETRY_STATUS:
            raise _Transient(f"HTTP {resp.status_code}")
        if resp.status_code >= 400:
            raise BackendConfigError(
                f"{self.base_url}/chat/completions answered HTTP {resp.status_code}: " f"{resp.text[:300]!r}"
            )
        try:
            content = resp.json()["choices"][0]["message"]["content"]
        except (ValueError, KeyError, IndexError, TypeError):
            raise _Transient(f"not a chat-completions answer: {resp.text[:120]!r}") from None
        return content if isinstance(content, str) else ""


class _Transient(Exception):
    """One failed try that a retry may fix."""


# ---------------------------------------------------------------------------------------------
# Captioner
# ---------------------------------------------------------------------------------------------
CAPTION_SYSTEM = "You write short, factual captions of objects in image crops. Answer with one noun phrase only."
CAPTION_PROMPT = (
    "The crop is centred on a {category}. In one short noun phrase (at most {max_words} words), name the "
    "object and its salient appearance: colour, viewpoint and setting, for example 'a black car viewed "
    "from behind on a street'. Do not give any measurement, distance or number, and do not mention "
    "boxes, outlines or annotations."
)
RETRY_NOTE = "\n\nYour previous answer was rejected: {feedback}. Answer again and fix this."
IMAGE_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp"}


def image_data_url(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CaptionUnavailable(f"crop {path} cannot be read ({exc.strerror or exc})") from None
    mime = IMAGE_MIME.get(path.suffix.lower(), "image/png")
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


class OpenAICaptioner:
    """The VLM captioner behind an OpenAI-compatible server."""

    is_standin = False

    def __init__(self, endpoint: CotEndpointConfig, cache: ResponseCache | None, seed: int = 0) -> None:
        self.endpoint, self.seed = endpoint, int(seed)
        self.client = ChatClient(endpoint, cache)
        self.backend_id = f"openai:{endpoint.model}"

    @property
    def requests_made(self) -> int:
        return self.client.requests_made

    @property
    def cache_hits(self) -> int:
        return self.client.cache_hits

    def request_body(self, req: CaptionRequest, attempt: int, feedback: str) -> dict:
        text = CAPTION_PROMPT.format(category=req.category, max_words=MAX_CAPTION_WORDS - 5)
        if feedback:
            text += RETRY_NOTE.format(feedback=feedback)
        content = [
            {"type": "image_url", "image_url": {"url": image_data_url(req.crop_path)}},
            {"type": "text", "text": text},
        ]
        return {
            "model": self.endpoint.model,
            "temperature": self.endpoint.temperature,
            "max_tokens": self.endpoint.max_tokens,
            "seed": stable_int(self.seed, req.key, attempt),
            "messages": [{"role": "system", "content": CAPTION_SYSTEM}, {"role": "user", "content": content}],
        }

    def caption(self, req: CaptionRequest, attempt: int, feedback: str) -> str:
        return self.client.complete(req.key, self.request_body(req, attempt, feedback))

    def describe(self) -> dict:
        return {
            "backend": self.backend_id,
            "is_standin": False,
            **endpoint_description(self.endpoint, self.client),
            "prompt_templates": {"system": CAPTION_SYSTEM, "user": CAPTION_PROMPT, "retry": RETRY_NOTE},
            "prompt_hash": text_hash(CAPTION_SYSTEM, CAPTION_PROMPT, RETRY_NOTE),
        }

    def close(self) -> None:
        self.client.close()


def endpoint_description(ep: CotEndpointConfig, client: ChatClient) -> dict:
    """Everything about an endpoint except the key itself."""
    return {
        "model": ep.model,
        "base_url": ep.base_url,
        "timeout_s": ep.timeout_s,
        "max_retries": ep.max_retries,
        "backoff_s": ep.backoff_s,
        "temperature": ep.temperature,
        "max_tokens": ep.max_tokens,
        "api_key_env": ep.api_key_env,
        "api_key_set": client._has_key,
    }


def text_hash(*parts: str) -> str:
    return hashlib.sha256("\x1f".join(parts).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# Composer
# ---------------------------------------------------------------------------------------------
COMPOSER_SYSTEM = """You write short chain-of-thought explanations that teach a vision-language model to correct the \
depth of a 3D bounding box. The box is drawn as a green wireframe over a photo of an object. You do not see the \
image: you get a caption of the object, its category, a scene hint, the evidence framing to use and the correct \
answer, and you explain how the picture shows it.

Write exactly four parts:
1. identify: one sentence naming the object; it must contain the category name given below, word for word; you \
may add the scene hint or viewpoint.
2. recall: when asked for, one sentence recalling a GENERIC world-knowledge size range for this kind of object in \
approximate units, hedged ("around", "about", "typically"), at most two significant digits per number \
(e.g. "Chairs typically span around 60 cm wide and 90 to 110 cm tall."). When told to skip it, use "".
3. evidence: one or two sentences describing how the wireframe is misaligned with the object (or that it fits), \
using only the cue the framing allows:
   - size cue: a box that is too far looks smaller than the object; too close, larger. Size words: \
{size_words}.
   - enclosure cue: a box that is too far fails to enclose the object, whose near surface protrudes in front of \
the wireframe's near face; too close, the wireframe encloses the object loosely, leaving empty volume. Enclosure \
words: {enclosure_words}.
4. decision: one sentence stating the implied depth error and the corrective action, e.g. "This indicates the box \
is too far from the camera, requiring a closer correction by a medium step."

Rules:
- Never state a distance, depth or any number with a unit except inside the recall sentence; no digits at all in \
evidence and decision.
- A size-only CoT must not use any enclosure word, an enclosure-only CoT no size word (in any part); a mixed CoT \
uses both cues.
- The decision must state exactly the given direction and step size and nothing else; an ok decision names no step.
- Do not write action tokens such as <depth_ok> and no "Action:" line; it is appended for you.
Answer with one JSON object {{"identify": "...", "recall": "...", "evidence": "...", "decision": "..."}} and nothing else."""
FRAMING_RULE = {
    "size": "Framing: SIZE ONLY. Use the size cue; do not use any enclosure word in any part.",
    "enclosure": "Framing: ENCLOSURE ONLY. Use the enclosure cue; do not use any size word in any part (in the "
    "recall write 'measure' or 'span', never 'size').",
    "mixed": "Framing: MIXED. Use both the size cue and the enclosure cue.",
}
CUE_HINT = {
    ("size", "CLOSER"): "the wireframe looks smaller than the object",
    ("size", "FARTHER"): "the wireframe looks larger than the object",
    ("size", "OK"): "the wireframe matches the object's apparent size",
    ("enclosure", "CLOSER"): "the wireframe fails to enclose the object: its near surface protrudes in front of the "
    "wireframe's near face",
    ("enclosure", "FARTHER"): "the wireframe encloses the object loosely, leaving empty volume",
    ("enclosure", "OK"): "the wireframe encloses the object snugly: nothing protrudes, no empty volume is left",
}
STRENGTH = {"SMALL": "slight", "MEDIUM": "clear", "LARGE": "strong"}
DECISION_RULE = {
    "CLOSER": "Correct answer: the box is TOO FAR from the camera and must move CLOSER by a {mag} step (write the "
    "words '{mag} step'). Evidence to describe ({strength}): {hint}.",
    "FARTHER": "Correct answer: the box is TOO CLOSE to the camera and must move FARTHER by a {mag} step (write the "
    "words '{mag} step'). Evidence to describe ({strength}): {hint}.",
    "OK": "Correct answer: the box is at the RIGHT DEPTH and needs no correction (name no step). Evidence to "
    "describe: {hint}.",
}
COMPOSER_USER = (
    "Object category: {category}\nCaption: {caption}\nScene: {scene}; viewpoint: {viewpoint}\n{framing}\n"
    "{recall}\n{decision}\nSample: {sample_json}"
)


def size_words() -> str:
    return ", ".join(SIZE_TERMS)


def enclosure_words() -> str:
    return ", ".join(ENCLOSURE_TERMS) + " (a * is any ending)"


def composer_system() -> str:
    return COMPOSER_SYSTEM.format(size_words=size_words(), enclosure_words=enclosure_words())


def evidence_hint(framing: str, direction: str) -> str:
    cues = ("size", "enclosure") if framing == "mixed" else (framing,)
    return "; and ".join(CUE_HINT[(c, direction)] for c in cues)


def sample_metadata(target: CotTarget) -> dict:
    """The machine-readable line of the prompt: no GT dimensions, depth or box."""
    return {
        "sample_id": target.sample_id,
        "category": target.category,
        "caption": target.caption,
        "scene": target.scene,
        "viewpoint": target.viewpoint,
        "framing": target.framing,
        "recall": "skip" if target.recall_skipped else "write",
        "direction": target.action.direction.name.lower(),
        "magnitude": target.action.magnitude.name.lower(),
    }


def composer_user(target: CotTarget, feedback: str) -> str:
    d = target.action.direction.name
    recall = (
        'Recall: skip it (use "").'
        if target.recall_skipped
        else "Recall: write it (a generic range for this kind of object, not this particular one)."
    )
    m = target.action.magnitude.name
    decision = DECISION_RULE[d].format(
        mag=m.lower(), strength=STRENGTH.get(m, ""), hint=evidence_hint(target.framing, d)
    )
    text = COMPOSER_USER.format(
        category=target.category,
        caption=target.caption,
        scene=target.scene,
        viewpoint=target.viewpoint,
        framing=FRAMING_RULE[target.framing],
        recall=recall,
        decision=decision,
        sample_json=json.dumps(sample_metadata(target), sort_keys=True),
    )
    return text + (RETRY_NOTE.format(feedback=feedback) if feedback else "")


def parse_steps(content: str) -> CotSteps:
    """The JSON answer (possibly in a ``` fence) -> CotSteps; BadAnswer when it is not one."""
    start, end = content.find("{"), content.rfind("}")
    if start < 0 or end <= start:
        raise BadAnswer(f"no JSON object in the answer {content[:80]!r}")
    try:
        obj = json.loads(content[start : end + 1])
    except json.JSONDecodeError as exc:
        raise BadAnswer(f"answer is not valid JSON ({exc.msg})") from None
    keys = ("identify", "recall", "evidence", "decision")
    if not isinstance(obj, dict) or any(k not in obj for k in keys):
        raise BadAnswer(f"answer must be a JSON object with keys {list(keys)}")
    vals = [obj[k] if isinstance(obj[k], str) else "" if obj[k] is None else None for k in keys]
    if any(v is None for v in vals):
        raise BadAnswer("every step must be a string")
    return CotSteps(*(" ".join(v.split()) for v in vals))


class OpenAIComposer:
    """The text-LLM composer behind an OpenAI-compatible server."""

    is_standin = False

    def __init__(self, endpoint: CotEndpointConfig, cache: ResponseCache | None, seed: int = 0) -> None:
        self.endpoint, self.seed = endpoint, int(seed)
        self.client = ChatClient(endpoint, cache)
        self.backend_id = f"openai:{endpoint.model}"

    @property
    def requests_made(self) -> int:
        return self.client.requests_made

    @property
    def cache_hits(self) -> int:
        return self.client.cache_hits

    def request_body(self, target: CotTarget, attempt: int, feedback: str) -> dict:
        return {
            "model": self.endpoint.model,
            "temperature": self.endpoint.temperature,
            "max_tokens": self.endpoint.max_tokens,
            "seed": stable_int(self.seed, target.sample_id, attempt),
            "response_format": {"type": "json_object"},
            "messages": [
                {"role": "system", "content": composer_system()},
                {"role": "user", "content": composer_user(target, feedback)},
            ],
        }

    def can_recall(self, category: str) -> bool:
        return category not in ("misc", "dontcare", "other")

    def compose(self, target: CotTarget, attempt: int, feedback: str, rng) -> CotSteps:  # noqa: ANN001
        return parse_steps(self.client.complete(target.sample_id, self.request_body(target, attempt, feedback)))

    def describe(self) -> dict:
        return {
            "backend": self.backend_id,
            "is_standin": False,
            **endpoint_description(self.endpoint, self.client),
            "prompt_templates": self.prompt_templates(),
            "prompt_hash": self.prompt_hash(),
        }

    @staticmethod
    def prompt_templates() -> dict:
        return {
            "system": composer_system(),
            "user": COMPOSER_USER,
            "framing": FRAMING_RULE,
            "decision": DECISION_RULE,
            "cue_hint": {f"{k[0]}:{k[1]}": v for k, v in CUE_HINT.items()},
            "strength": STRENGTH,
            "retry": RETRY_NOTE,
        }

    def prompt_hash(self) -> str:
        return text_hash(json.dumps(self.prompt_templates(), sort_keys=True))

    def close(self) -> None:
        self.client.close()

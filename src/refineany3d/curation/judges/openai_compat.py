"""Judge backend for an OpenAI-compatible chat-completions server (vLLM, SGLang, ...).

What a user runs for the paper's setting:

    vllm serve Qwen/Qwen3-VL-30B-A3B-Instruct --port 8000      # or: python -m sglang.launch_server ...
    export REFINEANY3D_API_KEY=...                               # only if the server wants one
    dvc exp run -S semantic_filter.backend=openai -S semantic_filter.base_url=http://HOST:8000/v1

Each crop goes as a PNG data URL in an `image_url` content part next to the prompt text. The
answer is constrained where the server supports it (`structured_output`: "json_schema" = the
OpenAI `response_format` that vLLM and SGLang accept; "vllm_structured_outputs" = vLLM >= 0.12's
`structured_outputs.json`; "guided_json" = vLLM < 0.12; "none") and validated against `Judgment`
regardless. Requests run on a thread pool of `concurrency` threads sharing one httpx client.
Transport failures (connection errors, timeouts, 408/409/429/5xx) are retried with exponential
backoff up to `max_retries` times, then the request is "unavailable"; answers that do not
validate are asked again up to `malformed_retries` times, then "malformed" (a reject). Any other
4xx (wrong model name, bad request) raises at once: it is a configuration error.

The API key is sent as `Authorization: Bearer ...` and lives only in the client's headers: it is
never logged, never part of `describe()`, errors or the cache.
"""

from __future__ import annotations

import base64
import logging
import random
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import cv2
import httpx

from .base import (
    SYSTEM_PROMPT,
    JudgeOutcome,
    JudgeRequest,
    MalformedAnswer,
    judgment_schema,
    parse_judgment,
    prompt_hash,
    render_prompt,
)

log = logging.getLogger(__name__)
STRUCTURED_OUTPUT_MODES = ("json_schema", "vllm_structured_outputs", "guided_json", "none")
RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})
MAX_BACKOFF_S = 60.0


class ServerConfigError(RuntimeError):
    """The server refused the request in a way a retry cannot fix (4xx other than 408/409/425/429)."""


class _Transient(Exception):
    """One failed try that may succeed when repeated."""


def image_data_url(image_rgb) -> str:
    """PNG (lossless: the model sees exactly the crop on the contact sheet) as a data URL."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding of the crop failed")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


class OpenAICompatJudge:
    """Chat-completions client with bounded concurrency, timeouts, retries and JSON validation."""

    backend = "openai-compat"

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: str | None = None,
        *,
        concurrency: int = 8,
        timeout_s: float = 60.0,
        max_retries: int = 3,
        malformed_retries: int = 2,
        backoff_s: float = 1.0,
        structured_output: str = "json_schema",
        max_tokens: int = 300,
        temperature: float = 0.0,
        seed: int = 0,
    ) -> None:
        if structured_output not in STRUCTURED_OUTPUT_MODES:
            raise ValueError(f"structured_output must be one of {STRUCTURED_OUTPUT_MODES}, got {structured_output!r}")
        self.model, self.base_url = model, base_url.rstrip("/")
        self.concurrency, self.timeout_s = max(1, int(concurrency)), float(timeout_s)
        self.max_retries, self.malformed_retries = int(max_retries), int(malformed_retries)
        self.backoff_s, self.structured_output = float(backoff_s), structured_output
        self.max_tokens, self.temperature, self.seed = int(max_tokens), float(temperature), int(seed)
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = httpx.Client(
            base_url=self.base_url,
            headers=headers,
            timeout=httpx.Timeout(self.timeout_s),
            limits=httpx.Limits(max_connections=self.concurrency),
        )
        self._has_key = bool(api_key)

    def __repr__(self) -> str:
        key = "***" if self._has_key else None
        return f"OpenAICompatJudge(base_url={self.base_url!r}, model={self.model!r}, api_key={key})"

    def describe(self) -> dict:
        return {
            "backend": self.backend,
            "model": self.model,
            "base_url": self.base_url,
            "stand_in": False,
            "structured_output": self.structured_output,
            "concurrency": self.concurrency,
            "timeout_s": self.timeout_s,
            "max_retries": self.max_retries,
            "malformed_retries": self.malformed_retries,
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
            "api_key_set": self._has_key,
            "prompt_hash": prompt_hash(),
        }

    def close(self) -> None:
        self._client.close()

    def judge(self, requests: Sequence[JudgeRequest]) -> list[JudgeOutcome]:
        if len(requests) <= 1 or self.concurrency == 1:
            return [self.judge_one(r) for r in requests]
        with ThreadPoolExecutor(max_workers=self.concurrency, thread_name_prefix="judge") as pool:
            return list(pool.map(self.judge_one, requests))

    def judge_one(self, req: JudgeRequest) -> JudgeOutcome:
        """Ask until the answer validates (or the malformed budget is spent)."""
        body = self.request_body(req)
        attempts, last_error, raw = 0, "", ""
        for _ in range(1 + self.malformed_retries):
            try:
                raw, n = self.post_with_retries(body, req.ann_id)
            except _Transient as exc:
                return JudgeOutcome(req.ann_id, "unavailable", error=str(exc), attempts=attempts + self.max_retries + 1)
            attempts += n
            try:
                return JudgeOutcome(req.ann_id, "ok", parse_judgment(raw), raw=raw, attempts=attempts)
            except MalformedAnswer as exc:
                last_error = str(exc)
                log.info("ann %d: malformed answer (%s), asking again", req.ann_id, last_error)
        return JudgeOutcome(
            req.ann_id,
            "malformed",
            error=f"judge answer malformed after {1 + self.malformed_retries} " f"answer(s): {last_error}",
            raw=raw,
            attempts=attempts,
        )

    def request_body(self, req: JudgeRequest) -> dict:
        content = [
            {"type": "image_url", "image_url": {"url": image_data_url(req.image)}},
            {"type": "text", "text": render_prompt(req.claimed_category, req.image.shape[0])},
        ]
        body = {
            "model": self.model,
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
            "seed": self.seed,
            "messages": [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": content}],
        }
        schema = judgment_schema()
        if self.structured_output == "json_schema":
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "judgment", "schema": schema, "strict": True},
            }
        elif self.structured_output == "vllm_structured_outputs":
            body["structured_outputs"] = {"json": schema}
        elif self.structured_output == "guided_json":
            body["guided_json"] = schema
        return body

    def post_with_retries(self, body: dict, ann_id: int) -> tuple[str, int]:
        """(message content, tries used); _Transient after 1 + max_retries failed tries."""
        for attempt in range(self.max_retries + 1):
            try:
                return self.post_once(body), attempt + 1
            except _Transient as exc:
                if attempt == self.max_retries:
                    raise _Transient(f"no answer after {attempt + 1} tries: {exc}") from None
                delay = self.backoff_delay(attempt, getattr(exc, "retry_after", None))
                log.info("ann %d: try %d failed (%s); retrying in %.2f s", ann_id, attempt + 1, exc, delay)
                time.sleep(delay)
        raise AssertionError("unreachable")

    def backoff_delay(self, attempt: int, retry_after: float | None) -> float:
        base = min(self.backoff_s * 2**attempt, MAX_BACKOFF_S)
        jittered = base * (0.75 + 0.5 * random.random())  # de-synchronise the threads
        return max(jittered, retry_after or 0.0)

    def post_once(self, body: dict) -> str:
        try:
            resp = self._client.post("/chat/completions", json=body)
        except httpx.TimeoutException as exc:
            raise _Transient(f"timeout after {self.timeout_s:g} s ({type(exc).__name__})") from None
        except httpx.TransportError as exc:
            raise _Transient(f"transport error {type(exc).__name__}: {exc}") from None
        if resp.status_code in RETRY_STATUS:
            err = _Transient(f"HTTP {resp.status_code}: {resp.text[:200]!r}")
            err.retry_after = _retry_after(resp)  # type: ignore[attr-defined]
            raise err
        if resp.status_code >= 400:
            raise ServerConfigError(
                f"{self.base_url}/chat/completions answered HTTP {resp.status_code}: " f"{resp.text[:500]!r}"
            )
        return message_content(resp)


def _retry_after(resp: httpx.Response) -> float | None:
    try:
        return min(float(resp.headers.get("retry-after", "")), MAX_BACKOFF_S)
    except ValueError:
        return None


def message_content(resp: httpx.Response) -> str:
    """choices[0].message.content of a chat-completions answer; a broken envelope is an answer
    that does not validate (MalformedAnswer is raised by the caller's parse), so return its text."""
    try:
        content = resp.json()["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError):
        return f"<invalid chat-completions response: {resp.text[:200]}>"
    return content if isinstance(content, str) else ""

"""The VLM decide backends of the refinement loop (refineany3d.refine.base.Decider).

`vlm`  (VLMDecider): the trained checkpoint in this process with transformers; batched,
       left-padded, greedy, the action grammar enforced by a LogitsProcessor (vlm.decode), so
       every decision is one of the 7 valid actions.
`vllm` (VLLMDecider): an OpenAI-compatible chat-completions server serving the exported
       folder, e.g.

           vllm serve models/refiner --served-model-name refiner --port 8000

       Each rendered crop goes as a PNG data URL with the contract's instruction; the action is
       read from the answer text as the local decoder reads its ids (`tokens.find_action`: the
       first direction token, then its step token; special tokens kept with
       `skip_special_tokens: false`). Without
       the CoT the assistant turn is prefilled with "Action: " (`continue_final_message`) and
       max_tokens = 3. Requests run on a thread pool; transport failures (connection errors,
       timeouts, 408/409/425/429/5xx) are retried with exponential backoff, then raise
       VLLMUnavailable; other 4xx raise ServerConfigError at once. An answer without a valid
       Action line is asked again `malformed_retries` times, then becomes <depth_ok> (no move)
       and is counted in `stats["fallback_ok"]` and `describe()`. The API key, if any, lives only
       in the client's headers.

A backend serving the tiny CPU model is named "vlm-tiny:..." / "vllm-tiny:..." (its `describe()`
carries the full label), so no metrics file shows it as the paper's model.

Specs (`make_vlm_decider`, also accepted by refineany3d.refine.backends.make_decider):
"vlm:<folder>", "vlm-nocot:<folder>", "vllm:<base_url>[,<exported folder>[,<model name>]]",
"vllm-nocot:...".
"""

from __future__ import annotations

import base64
import logging
import random
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import httpx
import numpy as np
import torch

from ..actions import ALL_ACTIONS
from ..errors import DataError, RefineAny3DError, redact_url
from ..refine.base import Decision, Query
from .prompt import NO_COT_PREFILL, prepare_image
from .runtime import CONTRACT_FILE, VLMRuntime
from .tokens import find_action, get_scheme

log = logging.getLogger(__name__)
RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})


class VLLMUnavailable(RefineAny3DError, RuntimeError):
    """The server gave no answer after all retries."""


class ServerConfigError(RefineAny3DError, RuntimeError):
    """A 4xx a retry cannot fix (wrong model name, bad request)."""


class VLMDecider:
    """The trained VLM, in process."""

    def __init__(
        self,
        model_dir: str | Path,
        use_cot: bool | None = None,
        max_cot_tokens: int | None = None,
        batch_size: int = 16,
        device: str = "auto",
        dtype: str = "auto",
        attn: str = "auto",
    ) -> None:
        """use_cot None = the folder's default (the contract's infer_use_cot)."""
        if not Path(model_dir).is_dir():
            raise DataError(model_dir, None, "VLM folder not found (vlm:DIR names an exported refiner or a run folder)")
        try:
            self.rt = VLMRuntime.load(model_dir, device=device, dtype=dtype, attn=attn)
        except (OSError, ValueError, KeyError) as e:  # no contract / run.json, no weights, a broken config
            msg = str(e).strip().splitlines()[0][:300] if str(e).strip() else type(e).__name__
            raise DataError(model_dir, None, f"not a loadable RefineAny3D VLM folder: {msg}") from None
        use_cot = bool(self.rt.description["use_cot"]) if use_cot is None else use_cot
        self.use_cot, self.max_cot_tokens, self.batch_size = use_cot, max_cot_tokens, batch_size
        kind = "vlm-tiny" if self.rt.label else "vlm"  # the tiny CPU model is named as such in every metrics file
        self.name = f"{kind}:{Path(model_dir).name}" + ("" if use_cot else ":no-cot")
        self.stats = {"calls": 0, "objects": 0, "invalid": 0, "decode_s": 0.0}
        self.last_answers: list[str] = []

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        t0 = time.perf_counter()
        res = self.rt.decode([q.image for q in queries], self.use_cot, self.max_cot_tokens, self.batch_size)
        self.stats["calls"] += 1
        self.stats["objects"] += len(res)
        self.stats["invalid"] += sum(not r.valid for r in res)
        self.stats["decode_s"] += time.perf_counter() - t0
        self.last_answers = [r.text for r in res]
        return [Decision(r.action) for r in res]

    def describe(self) -> dict:
        return {
            "backend": "vlm",
            "name": self.name,
            "model": str(self.rt.folder),
            "scheme": self.rt.scheme.name,
            "use_cot": self.use_cot,
            "label": self.rt.label,
            "stand_in": False,
            **self.stats,
        }


def image_data_url(image_rgb: np.ndarray) -> str:
    """Lossless PNG data URL of an RGB picture."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding failed")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def read_contract(contract: str | Path | None) -> dict:
    """The exported folder's action_tokens.json (a folder or the file), else the factored defaults."""
    if contract is None:
        scheme = get_scheme("factored")
        return {
            "scheme": scheme.name,
            "instruction": scheme.instruction,
            "image_side": 320,
            "max_cot_tokens": 160,
            "label": "",
        }
    from ..io.omni3d import read_json

    path = Path(contract)
    path = path / CONTRACT_FILE if path.is_dir() else path
    c = read_json(path)  # DataError naming the file when missing or not JSON
    missing = [k for k in ("scheme", "instruction") if not isinstance(c, dict) or k not in c]
    if missing:
        raise DataError(path, None, f"not an exported refiner's {CONTRACT_FILE}: no {', '.join(missing)}")
    return c


class VLLMDecider:
    """Client of an OpenAI-compatible server that serves the exported refiner."""

    def __init__(
        self,
        base_url: str,
        model: str = "refiner",
        contract: str | Path | None = None,
        api_key: str | None = None,
        *,
        use_cot: bool = True,
        max_cot_tokens: int | None = None,
        timeout_s: float = 60.0,
        max_retries: int = 3,
        backoff_s: float = 0.5,
        malformed_retries: int = 1,
        concurrency: int = 8,
        seed: int = 0,
    ) -> None:
        self.contract = read_contract(contract)
        self.scheme = get_scheme(self.contract["scheme"])
        self.base_url, self.model, self.use_cot = base_url.rstrip("/"), model, use_cot
        self.shown_url = redact_url(self.base_url)  # what messages, metrics and repr show: no password
        budget = self.contract.get("max_cot_tokens", 160) if max_cot_tokens is None else max_cot_tokens
        self.max_cot_tokens = int(budget)
        self.timeout_s, self.max_retries, self.backoff_s = float(timeout_s), int(max_retries), float(backoff_s)
        self.malformed_retries, self.concurrency, self.seed = int(malformed_retries), max(1, int(concurrency)), seed
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = httpx.Client(
            base_url=self.base_url,
            headers=headers,
            timeout=httpx.Timeout(self.timeout_s),
            limits=httpx.Limits(max_connections=self.concurrency),
        )
        kind = "vllm-tiny" if self.contract.get("label") else "vllm"
        self.name = f"{kind}:{model}" + ("" if use_cot else ":no-cot")
        self.stats = {"requests": 0, "retries": 0, "malformed": 0, "fallback_ok": 0}

    def __repr__(self) -> str:
        return f"VLLMDecider(base_url={self.shown_url!r}, model={self.model!r})"

    def close(self) -> None:
        self._client.close()

    def describe(self) -> dict:
        return {
            "backend": "vllm",
            "name": self.name,
            "base_url": self.shown_url,
            "model": self.model,
            "scheme": self.scheme.name,
            "use_cot": self.use_cot,
            "timeout_s": self.timeout_s,
            "max_retries": self.max_retries,
            "label": self.contract.get("label", ""),
            "stand_in": False,
            **self.stats,
        }

    def decide(self, queries: Sequence[Query]) -> list[Decision]:
        images = [q.image for q in queries]
        if len(images) <= 1 or self.concurrency == 1:
            return [self.decide_image(im) for im in images]
        with ThreadPoolExecutor(max_workers=self.concurrency, thread_name_prefix="vllm") as pool:
            return list(pool.map(self.decide_image, images))

    def decide_image(self, image: np.ndarray) -> Decision:
        body = self.request_body(image)
        text = ""
        for _ in range(1 + self.malformed_retries):
            text = self.post_with_retries(body)
            try:
                return Decision(find_action(self.scheme, ("" if self.use_cot else NO_COT_PREFILL) + text))
            except ValueError:
                self.stats["malformed"] += 1
                log.info("vllm: answer without a valid Action line: %r", text[-200:])
        self.stats["fallback_ok"] += 1
        return Decision(ALL_ACTIONS[6])

    def request_body(self, image: np.ndarray) -> dict:
        side = int(self.contract.get("image_side", 320))
        content = [
            {"type": "image_url", "image_url": {"url": image_data_url(prepare_image(image, side))}},
            {"type": "text", "text": self.contract["instruction"]},
        ]
        messages = [{"role": "user", "content": content}]
        body = {
            "model": self.model,
            "messages": messages,
            "temperature": 0.0,
            "seed": self.seed,
            "max_tokens": self.max_cot_tokens + 3 if self.use_cot else 3,
            "skip_special_tokens": False,
            "spaces_between_special_tokens": False,
        }
        if not self.use_cot:
            messages.append({"role": "assistant", "content": NO_COT_PREFILL})
            body.update({"continue_final_message": True, "add_generation_prompt": False})
        return body

    def post_with_retries(self, body: dict) -> str:
        last = ""
        for attempt in range(self.max_retries + 1):
            try:
                return self.post_once(body)
            except (httpx.TransportError, _Retryable) as exc:
                last = redact_url(f"{type(exc).__name__}: {exc}")
                if attempt == self.max_retries:
                    break
                self.stats["retries"] += 1
                delay = min(self.backoff_s * 2**attempt, 30.0) * (0.75 + 0.5 * random.random())
                log.info("vllm: try %d failed (%s); retrying in %.2f s", attempt + 1, last, delay)
                time.sleep(delay)
        raise VLLMUnavailable(f"{self.shown_url}: no answer after {self.max_retries + 1} tries: {last}")

    def post_once(self, body: dict) -> str:
        self.stats["requests"] += 1
        resp = self._client.post("/chat/completions", json=body)
        if resp.status_code in RETRY_STATUS:
            raise _Retryable(f"HTTP {resp.status_code}")
        if resp.status_code >= 400:
            raise ServerConfigError(f"{self.shown_url}: HTTP {resp.status_code}: {resp.text[:300]}")
        try:
            return resp.json()["choices"][0]["message"]["content"] or ""
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise _Retryable(f"response not in the chat-completions schema: {exc}") from None


class _Retryable(Exception):
    """One failed try that may succeed when repeated."""


def make_vlm_decider(spec: str, threads: int | None = None, **options):
    """A VLM decider from a spec string, or None when the spec is not a VLM one.

        vlm:<folder>          the folder's default CoT setting (the contract's infer_use_cot)
        vlm-nocot:<folder>    skip the CoT
        vllm:<base_url>[,<exported folder for the contract>[,<served model name>]]
        vllm-nocot:...

    `threads` sets torch's CPU threads for the in-process backend (the registry passes it)."""
    kind, _, target = spec.partition(":")
    if kind in ("vlm", "vlm-nocot") and target:
        if threads and not torch.cuda.is_available():
            torch.set_num_threads(int(threads))
        return VLMDecider(target, use_cot=None if kind == "vlm" else False, **options)
    if kind in ("vllm", "vllm-nocot") and target:
        url, _, rest = target.partition(",")
        contract, _, model = rest.partition(",")
        if contract:
            options.setdefault("contract", contract)
        if model:
            options.setdefault("model", model)
        return VLLMDecider(url, use_cot=kind == "vllm", **options)
    return None


def vlm_factory(spec: str, threads: int = 2, seed: int = 0, **_):
    """The registry's factory for the four VLM prefixes (refine.backends registers it by name)."""
    return make_vlm_decider(spec, threads=threads)

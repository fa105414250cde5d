"""A small OpenAI-compatible chat-completions server over a local VLM folder (transformers).

For CPU demos and the tests of the `vllm` backend; production serving is vLLM
(`vllm serve models/refiner`). It speaks the subset of the schema the backend uses:

    GET  /v1/models
    POST /v1/chat/completions   messages with image_url (data: URL) + text parts, max_tokens,
                                continue_final_message / add_generation_prompt (prefill),
                                skip_special_tokens (default true, as in vLLM)

The request's messages go through the folder's own chat template; decoding is greedy with the
action grammar (vlm.decode), the free-text budget being max_tokens - 3. `fail_first` and
`delay_s` inject faults (503 answers, slow answers) so tests can exercise the client's retries
and timeouts; they default to off.

    python -m refineany3d.vlm.serve models/refiner --port 8000
"""

from __future__ import annotations

import argparse
import base64
import json
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

from .decode import decode_batch
from .runtime import VLMRuntime


def decode_data_url(url: str) -> np.ndarray:
    """RGB uint8 picture of a data: URL (PNG/JPEG)."""
    if not url.startswith("data:") or "," not in url:
        raise ValueError("only data: URLs are accepted")
    raw = base64.b64decode(url.split(",", 1)[1])
    bgr = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("the data URL is not a decodable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def hf_messages(messages: list[dict]) -> tuple[list[dict], list[np.ndarray]]:
    """OpenAI content parts -> HF chat messages (image placeholders) + the decoded images."""
    out, images = [], []
    for m in messages:
        content = m.get("content")
        if isinstance(content, str):
            out.append({"role": m["role"], "content": [{"type": "text", "text": content}]})
            continue
        parts = []
        for part in content or []:
            if part.get("type") == "image_url":
                images.append(decode_data_url(part["image_url"]["url"]))
                parts.append({"type": "image"})
            elif part.get("type") == "text":
                parts.append({"type": "text", "text": part["text"]})
        out.append({"role": m["role"], "content": parts})
    return out, images


class VLMServer:
    """One model, one lock (generate calls are serialised), a ThreadingHTTPServer on host:port."""

    def __init__(
        self,
        folder,
        host: str = "127.0.0.1",
        port: int = 0,
        model_name: str = "refiner",
        fail_first: int = 0,
        delay_s: float = 0.0,
        device: str = "cpu",
    ) -> None:
        self.rt = VLMRuntime.load(folder, device=device)
        self.model_name, self.fail_first, self.delay_s = model_name, int(fail_first), float(delay_s)
        self.requests, self.lock = 0, threading.Lock()
        self.httpd = ThreadingHTTPServer((host, port), self.handler_class())
        self.httpd.daemon_threads = False  # server_close() joins in-flight requests (no torch call killed at exit)
        self.thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> VLMServer:
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True, name="vlm-serve")
        self.thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def complete(self, body: dict) -> dict:
        """The chat-completions answer for one request body."""
        msgs, images = hf_messages(body.get("messages", []))
        if len(images) != 1:
            raise ValueError(f"expected exactly one image, got {len(images)}")
        cont = bool(body.get("continue_final_message", False))
        proc = self.rt.processor
        prompt = proc.apply_chat_template(
            msgs, tokenize=False, add_generation_prompt=not cont, continue_final_message=cont
        )
        prefill = msgs[-1]["content"][0]["text"] if cont and msgs[-1]["role"] == "assistant" else ""
        budget = max(0, int(body.get("max_tokens", 163)) - 3)
        with self.lock:
            res = decode_batch(self.rt.model, self.rt.encoder, self.rt.vocab, images, True, budget, [prompt], prefill)[
                0
            ]
        text = res.text[len(prefill) :]
        if body.get("skip_special_tokens", True):
            for tok in self.rt.processor.tokenizer.all_special_tokens:
                text = text.replace(tok, "")
        return {
            "id": f"chatcmpl-{uuid.uuid4().hex[:12]}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": self.model_name,
            "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": text}}],
            "usage": {"completion_tokens": res.n_tokens},
        }

    def handler_class(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # quiet
                return

            def reply(self, code: int, obj: dict) -> None:
                data = json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self) -> None:
                if self.path.rstrip("/") == "/v1/models":
                    return self.reply(200, {"object": "list", "data": [{"id": server.model_name, "object": "model"}]})
                self.reply(404, {"error": {"message": f"no route {self.path}"}})

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))) or b"{}")
                with server.lock:
                    server.requests += 1
                    n = server.requests
                if self.path.rstrip("/") != "/v1/chat/completions":
                    return self.reply(404, {"error": {"message": f"no route {self.path}"}})
                if n <= server.fail_first:
                    return self.reply(503, {"error": {"message": "injected failure"}})
                if body.get("model") != server.model_name:
                    return self.reply(404, {"error": {"message": f"model {body.get('model')!r} is not served"}})
                time.sleep(server.delay_s)
                try:
                    self.reply(200, server.complete(body))
                except ValueError as exc:
                    self.reply(400, {"error": {"message": str(exc)}})

        return Handler


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--served-model-name", default="refiner")
    args = ap.parse_args(argv)
    srv = VLMServer(args.folder, args.host, args.port, args.served_model_name)
    print(f"serving {args.folder} as {args.served_model_name!r} on {srv.base_url}")
    srv.httpd.serve_forever()


if __name__ == "__main__":
    main()

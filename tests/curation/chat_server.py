"""A real HTTP server on 127.0.0.1 that speaks the OpenAI chat-completions schema, for the
semantic-judge tests. It answers from a script per claimed category (read from the prompt text):
each hit pops the next action of that category's list (the last action repeats):

  "ok"         -> a valid Judgment JSON (from `answer_for(category)`)
  "500"        -> HTTP 500
  "429"        -> HTTP 429 with Retry-After: 0
  "400"        -> HTTP 400 (a configuration error)
  "sleep"      -> sleeps `sleep_s` before answering ok (the client times out first)
  "malformed"  -> 200 with a message that is not JSON
  "badschema"  -> 200 with JSON that misses keys
  "envelope"   -> 200 with a body that is not a chat-completions object

It records every hit (category, Authorization header, body) and the peak number of requests in flight.
"""

from __future__ import annotations

import json
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

CLAIM = re.compile(r'claims the object is: "([^"]*)"')


def judgment_dict(category: str, **overrides) -> dict:
    ans = {
        "recognizable": True,
        "predicted_category": category,
        "category_agreement": "agree",
        "occlusion": "none",
        "edge_truncation": "none",
        "box_tightness": "tight",
        "image_quality": "good",
        "rationale": f"a clearly visible {category}",
    }
    ans.update(overrides)
    return ans


class ChatServer:
    """ThreadingHTTPServer in a daemon thread; use as a context manager."""

    def __init__(
        self,
        script: dict[str, list[str]] | None = None,
        answers: dict[str, dict] | None = None,
        sleep_s: float = 1.0,
        delay_s: float = 0.0,
    ) -> None:
        self.script = {k: list(v) for k, v in (script or {}).items()}
        self.answers = answers or {}
        self.sleep_s, self.delay_s = sleep_s, delay_s
        self.hits: list[dict] = []
        self.lock = threading.Lock()
        self.in_flight = self.peak_in_flight = 0
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def __enter__(self) -> ChatServer:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def hits_for(self, category: str) -> int:
        return sum(h["category"] == category for h in self.hits)

    def next_action(self, category: str) -> str:
        with self.lock:
            actions = self.script.get(category, ["ok"])
            return actions.pop(0) if len(actions) > 1 else actions[0]

    def answer_for(self, category: str) -> dict:
        return self.answers.get(category, judgment_dict(category))

    def _handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # keep test output quiet
                pass

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                text = next(c["text"] for c in body["messages"][-1]["content"] if c["type"] == "text")
                m = CLAIM.search(text)
                category = m.group(1) if m else "?"
                with server.lock:
                    server.hits.append(
                        {
                            "category": category,
                            "auth": self.headers.get("Authorization"),
                            "path": self.path,
                            "body": body,
                        }
                    )
                    server.in_flight += 1
                    server.peak_in_flight = max(server.peak_in_flight, server.in_flight)
                try:
                    time.sleep(server.delay_s)
                    self.respond(server.next_action(category), category)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client timed out and closed the connection
                finally:
                    with server.lock:
                        server.in_flight -= 1

            def respond(self, action: str, category: str) -> None:
                if action in ("500", "429", "400"):
                    headers = {"Retry-After": "0"} if action == "429" else {}
                    return self.send(int(action), {"error": {"message": f"scripted {action}"}}, headers)
                if action == "sleep":
                    time.sleep(server.sleep_s)
                if action == "envelope":
                    return self.send(200, {"unexpected": "shape"})
                content = {
                    "malformed": "Sure! The object is a car, fully visible.",
                    "badschema": json.dumps({"recognizable": True}),
                }.get(action)
                if content is None:
                    content = json.dumps(server.answer_for(category))
                self.send(
                    200,
                    {
                        "id": "cmpl-test",
                        "object": "chat.completion",
                        "model": body_model(self),
                        "choices": [
                            {"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}
                        ],
                    },
                )

            def send(self, status: int, obj: dict, headers: dict | None = None) -> None:
                data = json.dumps(obj).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

        def body_model(handler) -> str:
            return server.hits[-1]["body"].get("model", "?") if server.hits else "?"

        return Handler

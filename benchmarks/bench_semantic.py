"""Throughput of the semantic filter's client side, on this machine.

* `crop_and_heuristic`: annotations/s through crop building (read image once per image, 336 px
  crop + red box + source patch) and the HeuristicJudge stand-in (`judge_rows` on a synthetic
  table of 1242 x 375 images, 8 objects each).
* `openai_client`: requests/s of OpenAICompatJudge (PNG + base64 encoding, JSON validation,
  thread pool) against a local chat-completions stub that answers after `latency_s`, at
  concurrency 1 and 8: the speed-up is what bounded concurrency buys against a real server's
  latency (a vLLM server's own throughput is not measured here).

    python benchmarks/bench_semantic.py          # prints one JSON line, writes metrics/bench_semantic.json
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa

from refineany3d.curation.judges import HeuristicJudge, OpenAICompatJudge
from refineany3d.curation.semantic import judge_rows, make_request
from refineany3d.io.atomic import atomic_write_json

ANSWER = json.dumps(
    {
        "recognizable": True,
        "predicted_category": "car",
        "category_agreement": "agree",
        "occlusion": "none",
        "edge_truncation": "none",
        "box_tightness": "tight",
        "image_quality": "good",
        "rationale": "stub",
    }
)


def synthetic_table(root: Path, n_images: int, per_image: int, seed: int = 0) -> pa.Table:
    """PNG images under root and an annotations table (the columns the stage reads)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n_images):
        img = rng.integers(0, 255, (375, 1242, 3), dtype=np.uint8)
        cv2.imwrite(str(root / f"{i}.png"), img)
        for k in range(per_image):
            w, h = rng.uniform(40, 300), rng.uniform(40, 200)
            x, y = rng.uniform(0, 1242 - w), rng.uniform(0, 375 - h)
            box = [x, y, x + w, y + h]
            rows.append(
                {
                    "ann_id": i * 100 + k,
                    "dataset": "Bench",
                    "image_root": str(root),
                    "file_path": f"{i}.png",
                    "category_name": "car",
                    "bbox2D_tight": box,
                    "bbox2D_proj": box,
                    "visibility": 1.0,
                    "truncation": 0.0,
                    "iou_tight_proj": 0.95,
                }
            )
    return pa.Table.from_pylist(rows)


def bench_heuristic(root: Path, n_images: int = 24, per_image: int = 8) -> dict:
    table = synthetic_table(root, n_images, per_image)
    judge_rows(table, range(8), HeuristicJudge(), progress=False)  # warm-up
    t0 = time.perf_counter()
    res = judge_rows(table, range(table.num_rows), HeuristicJudge(), progress=False)
    dt = time.perf_counter() - t0
    return {"annotations": table.num_rows, "ann_per_s": table.num_rows / dt, "kept": res.kept.num_rows}


class StubServer:
    """Chat-completions stub: sleeps latency_s, then returns a valid judgment."""

    def __init__(self, latency_s: float) -> None:
        latency = latency_s

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:
                pass

            def do_POST(self) -> None:
                self.rfile.read(int(self.headers["Content-Length"]))
                time.sleep(latency)
                body = json.dumps({"choices": [{"message": {"role": "assistant", "content": ANSWER}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"


def bench_openai(n_requests: int = 64, latency_s: float = 0.05) -> dict:
    img = np.random.default_rng(1).integers(0, 255, (375, 1242, 3), dtype=np.uint8)
    cols = {
        "ann_id": list(range(n_requests)),
        "category_name": ["car"] * n_requests,
        "bbox2D_proj": [[500.0, 100.0, 700.0, 300.0]] * n_requests,
    }
    reqs = [make_request(cols, i, img, [500.0, 100.0, 700.0, 300.0]) for i in range(n_requests)]
    server = StubServer(latency_s)
    out = {"latency_s": latency_s, "requests": n_requests}
    try:
        for conc in (1, 8):
            judge = OpenAICompatJudge(server.url, "stub", concurrency=conc, timeout_s=10)
            judge.judge(reqs[:2])  # warm-up (connection)
            t0 = time.perf_counter()
            outs = judge.judge(reqs)
            dt = time.perf_counter() - t0
            judge.close()
            assert all(o.status == "ok" for o in outs)
            out[f"req_per_s_c{conc}"] = n_requests / dt
    finally:
        server.httpd.shutdown()
    out["speedup_c8"] = out["req_per_s_c8"] / out["req_per_s_c1"]
    return out


def bench_semantic() -> dict:
    with tempfile.TemporaryDirectory() as d:
        heur = bench_heuristic(Path(d))
    return {"bench": "semantic", "crop_and_heuristic": heur, "openai_client": bench_openai()}


if __name__ == "__main__":
    res = bench_semantic()
    atomic_write_json(Path("metrics/bench_semantic.json"), res, indent=2)
    print(json.dumps(res))

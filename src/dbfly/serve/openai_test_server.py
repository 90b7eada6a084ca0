"""A small OpenAI-compatible chat server answering with a local model (the tiny one in tests), so
that policy=openai is tested without vLLM: POST /v1/chat/completions (images as data URLs,
temperature 0 only, ``response_format`` json_schema of a variant's answer -> constrained
decoding), GET /v1/models. One request at a time; for tests and demos, not for production.

    python -m dbfly.serve.openai_test_server --model-dir DIR --image-size 128 --port 8000
"""
from __future__ import annotations

import argparse
import base64
import io
import json
import threading
import time
from collections import Counter
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import SimpleNamespace

import numpy as np

from ..policy.vlm import VLMPolicy
from ..prompting import answer_json_schema
from ..variants import VARIANTS

MAX_BODY = 32 * 2**20


class _ChatPolicy(VLMPolicy):
    """VLMPolicy.generate on the request's own messages (so the answer equals the local policy's)."""

    def messages(self, item):
        return item.hf_messages


class ChatBackend:
    def __init__(self, model, processor, image_size: int, name: str = "tiny"):
        self.model, self.processor, self.image_size, self.name = model, processor, int(image_size), name
        self._policies: dict = {}
        self.lock = threading.Lock()
        self.stats = Counter()

    def _policy(self, variant: "str | None") -> _ChatPolicy:
        key = variant or "free"
        if key not in self._policies:
            self._policies[key] = _ChatPolicy(self.model, self.processor, variant or "full", self.image_size,
                                              decoding="constrained" if variant else "free")
        return self._policies[key]

    def complete(self, body: dict) -> dict:
        if float(body.get("temperature", 1.0)) != 0.0:
            raise ValueError("this test server decodes greedily only: send temperature 0")
        variant = schema_variant(body.get("response_format"))
        msgs, images = hf_messages(body["messages"])
        pol = self._policy(variant)
        item = SimpleNamespace(hf_messages=msgs, observation=SimpleNamespace(front=images[0], down=images[1]))
        with self.lock:
            pol.max_new_tokens = int(body.get("max_tokens") or body.get("max_completion_tokens") or 256)
            before = pol.stats["generated_tokens"]
            text = pol.generate([item])[0]
            n = pol.stats["generated_tokens"] - before
        self.stats["requests"] += 1
        self.stats["guided" if variant else "free"] += 1
        finish = "length" if n >= pol.max_new_tokens else "stop"
        return {"id": f"chatcmpl-{self.stats['requests']}", "object": "chat.completion", "created": int(time.time()),
                "model": body.get("model", self.name),
                "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": finish}],
                "usage": {"prompt_tokens": 0, "completion_tokens": n, "total_tokens": n}}


def schema_variant(response_format) -> "str | None":
    """The variant whose answer schema the request asks for (None: free decoding)."""
    if not response_format or response_format.get("type") == "text":
        return None
    if response_format.get("type") != "json_schema":
        raise ValueError(f"response_format type {response_format.get('type')!r} not supported (json_schema only)")
    schema = (response_format.get("json_schema") or {}).get("schema")
    for name in VARIANTS:
        if answer_json_schema(name) == schema:
            return name
    raise ValueError("response_format: only the answer schema of a dbfly variant is supported")


def _image(url: str) -> np.ndarray:
    from PIL import Image

    head, _, data = url.partition(",")
    if not head.startswith("data:image/") or ";base64" not in head:
        raise ValueError("images must be base64 data URLs (nothing is downloaded)")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))


def hf_messages(messages: list[dict]) -> "tuple[list[dict], list[np.ndarray]]":
    """OpenAI chat messages -> HF messages with image placeholders + the images in order."""
    out, images = [], []
    for m in messages:
        content = m["content"]
        parts = [{"type": "text", "text": content}] if isinstance(content, str) else []
        for c in content if not isinstance(content, str) else []:
            if c["type"] == "image_url":
                images.append(_image(c["image_url"]["url"]))
                parts.append({"type": "image"})
            elif c["type"] == "text":
                parts.append({"type": "text", "text": c["text"]})
            else:
                raise ValueError(f"content part {c['type']!r} not supported")
        out.append({"role": m["role"], "content": parts})
    if len(images) != 2:
        raise ValueError(f"expected the two views (front, down), got {len(images)} images")
    return out, images


def make_handler(backend: ChatBackend):
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):  # quiet: tests read counters, not logs
            pass

        def _send(self, status: int, obj: dict) -> None:
            data = json.dumps(obj).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_GET(self):
            if self.path.rstrip("/") == "/v1/models":
                return self._send(200, {"object": "list", "data": [{"id": backend.name, "object": "model"}]})
            self._send(404, {"error": {"message": f"unknown path {self.path}"}})

        def do_POST(self):
            if self.path.rstrip("/") != "/v1/chat/completions":
                return self._send(404, {"error": {"message": f"unknown path {self.path}"}})
            n = int(self.headers.get("Content-Length") or 0)
            if n > MAX_BODY:
                return self._send(413, {"error": {"message": "request too large"}})
            try:
                body = json.loads(self.rfile.read(n))
                reply = backend.complete(body)
            except (ValueError, KeyError, TypeError) as e:
                backend.stats["bad_requests"] += 1
                return self._send(400, {"error": {"message": f"{type(e).__name__}: {e}", "type": "invalid_request_error"}})
            self._send(200, reply)

    return Handler


def start(backend: ChatBackend, host: str = "127.0.0.1", port: int = 0):
    """(server, base_url) serving in a daemon thread; server.shutdown() stops it."""
    httpd = ThreadingHTTPServer((host, port), make_handler(backend))
    threading.Thread(target=httpd.serve_forever, name="openai-test-server", daemon=True).start()
    return httpd, f"http://{host}:{httpd.server_address[1]}/v1"


def main() -> None:
    from ..model.loading import load_model_and_processor

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model-dir", required=True)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    a = ap.parse_args()
    model, processor = load_model_and_processor(a.model_dir)
    httpd, url = start(ChatBackend(model, processor, a.image_size), a.host, a.port)
    print(f"OpenAI-compatible test server at {url}", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        httpd.shutdown()


if __name__ == "__main__":
    main()

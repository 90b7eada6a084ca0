"""policy=openai: a VLM behind an OpenAI-compatible chat server (vLLM, SGLang, ...).

The same chat messages as the local VLM policy (system prompt, the front and down views as PNG
data URLs in that order, then the user text), greedy (temperature 0), the released token limit,
guided decoding through ``response_format`` with the answer's JSON schema (``guided=none`` for
servers without it), the requests of a batch sent concurrently, and the answers read by the
released parser (its fallbacks counted per decision as for the local policy). A request that
still fails after the client's retries gives the parse fallback (stop "no", zero waypoints) with
reason ``request_failed:<error>``, counted in ``stats`` and in the episode's fallbacks."""
from __future__ import annotations

import base64
import logging
import os
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

from ..prompting import answer_json_schema, build_messages, parse_answer
from ..decision import Decision
from .stopping import DetectorStop, ThresholdStop
from .wire import encode_image

log = logging.getLogger("dbfly.openai")
GUIDED = ("json_schema", "none")


def data_url(image, fmt: str = "png") -> str:
    enc = encode_image(image, fmt)
    return f"data:image/{fmt};base64," + base64.b64encode(enc["data"]).decode()


def chat_messages(hf_messages: list[dict], images: Sequence, fmt: str = "png") -> list[dict]:
    """HF chat messages with image placeholders (prompting.build_messages) -> OpenAI chat messages,
    the images filled in order as data URLs."""
    it = iter(images)
    out = []
    for m in hf_messages:
        parts = []
        for c in m["content"]:
            if c["type"] == "image":
                parts.append({"type": "image_url", "image_url": {"url": data_url(next(it), fmt)}})
            else:
                parts.append({"type": "text", "text": c["text"]})
        if m["role"] == "system":  # plain text: some servers accept only a string system message
            out.append({"role": "system", "content": "".join(p["text"] for p in parts)})
        else:
            out.append({"role": m["role"], "content": parts})
    return out


class OpenAIPolicy:
    def __init__(self, base_url: str, model: str, variant=None, image_size: "int | None" = None, max_tokens: int = 256,
                 guided: str = "json_schema", concurrency: int = 8, retries: int = 3, timeout_s: float = 120.0,
                 api_key_env: "str | None" = "OPENAI_API_KEY", image_format: str = "png",
                 detector_max_depth: "float | None" = None, threshold_stop: "dict | None" = None,
                 extra_body: "dict | None" = None, render_size: "int | None" = None):
        from openai import OpenAI

        from .remote import _as_variant

        self.variant = _as_variant(variant) if variant is not None else _as_variant("full")
        if self.variant.name == "dg3vln_style":
            raise ValueError("variant dg3vln_style rewrites the cue from the detector online: use policy=vlm")
        if guided not in GUIDED:
            raise ValueError(f"policy.guided must be one of {GUIDED}, got {guided!r}")
        key = os.environ.get(api_key_env, "") if api_key_env else ""
        self.client = OpenAI(base_url=base_url, api_key=key or "EMPTY", max_retries=int(retries), timeout=float(timeout_s))
        # image_size: the views go out at the model's input size; render_size: what the simulator renders (config only)
        self.model, self.image_size, self.max_tokens, self.render_size = model, image_size, int(max_tokens), render_size
        self.guided, self.image_format, self.extra_body = guided, image_format, dict(extra_body or {})
        self.name = f"openai[{model},{self.variant.name},{guided}]"
        self.decoding = "constrained" if guided == "json_schema" else "free"
        sp = self.variant.stop_policy
        self.stop = None if sp == "model" else ThresholdStop(**(threshold_stop or {})) if sp == "threshold" else \
            DetectorStop(max_depth=detector_max_depth or 18.0)
        self._pool = ThreadPoolExecutor(max_workers=int(concurrency), thread_name_prefix="dbfly-openai")
        self.stats = Counter()

    def reset(self, episodes) -> None:
        pass

    def messages(self, item) -> list[dict]:
        ep = item.episode
        hf = build_messages(ep.instruction, ep.prior, item.corridor_state if self.variant.corridor else None, self.variant)
        views = (item.observation.front, item.observation.down)
        if self.image_size is not None:  # the model's training input size, so the server's processor sees the same pixels
            from ..model.loading import resize_views

            views = resize_views(views, int(self.image_size))
        return chat_messages(hf, views, self.image_format)

    def _request(self, item) -> "tuple[str | None, str | None]":
        kw = {}
        if self.guided == "json_schema":
            kw["response_format"] = {"type": "json_schema",
                                     "json_schema": {"name": f"dbfly_{self.variant.name}", "schema": answer_json_schema(self.variant),
                                                     "strict": True}}
        try:
            r = self.client.chat.completions.create(model=self.model, messages=self.messages(item), temperature=0.0,
                                                    max_tokens=self.max_tokens, extra_body=self.extra_body or None, **kw)
        except Exception as e:  # noqa: BLE001 - after the client's own retries: counted, the step falls back
            self.stats[f"request_failed:{type(e).__name__}"] += 1
            if self.stats["request_failures_logged"] < 3:
                self.stats["request_failures_logged"] += 1
                log.warning("request to %s failed: %s: %s", self.client.base_url, type(e).__name__, e)
            return None, type(e).__name__
        choice = r.choices[0]
        self.stats[f"finish:{choice.finish_reason}"] += 1
        if r.usage is not None:
            self.stats["completion_tokens"] += int(r.usage.completion_tokens or 0)
        return choice.message.content or "", None

    def act(self, batch: Sequence) -> list[Decision]:
        out = []
        for (text, err), item in zip(self._pool.map(self._request, batch), batch):
            self.stats["decisions"] += 1
            d = Decision.fallback("", f"request_failed:{err}", self.variant) if err else parse_answer(text, self.variant)
            if self.stop is not None:
                d.stop = self.stop(d, item)
            out.append(d)
        return out

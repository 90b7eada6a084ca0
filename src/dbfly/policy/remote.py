"""policy=remote: the evaluator's (and a vehicle's) client of dbfly-serve.

One request per decision step carries every active episode's step. A reply that does not come
within ``timeout_s`` raises :class:`RemoteTimeout` (the closed loop counts it as a policy fault
of each episode and flies on: hover, as the parse fallback); a dropped connection or a "busy"
reply is retried after an exponential backoff, reconnecting and re-checking the handshake, up to
``retries`` times, then :class:`RemoteUnavailable`. Every retry, reconnect and timeout is counted
in ``stats``."""
from __future__ import annotations

import itertools
import logging
import os
import random
import time
from collections import Counter
from pathlib import Path
from typing import Callable, Sequence

from .wire import PROTOCOL_VERSION, WireError, decisions_from_wire, pack, steps_of, unpack, variant_summary

log = logging.getLogger("dbfly.remote")


class RemoteError(RuntimeError):
    """The server refused the request (its code and message)."""

    def __init__(self, code: str, message: str):
        super().__init__(f"server refused ({code}): {message}")
        self.code = code


class RemoteTimeout(TimeoutError):
    pass


class RemoteUnavailable(ConnectionError):
    pass


class RemoteHandshakeError(RuntimeError):
    """The server serves something else than this run evaluates (or another protocol)."""


def api_key_from(env_var: "str | None", key_file: "str | None") -> "str | None":
    """The key from a file, else from the environment variable (never from the command line)."""
    if key_file:
        return Path(key_file).read_text().strip()
    if not env_var:
        return None
    return os.environ.get(env_var, "").strip() or None


def _as_variant(v):
    from ..variants import Variant, get_variant, variant_from_config

    if v is None or isinstance(v, Variant):
        return v
    return get_variant(v) if isinstance(v, str) else variant_from_config(v)


def open_ws(url: str, **kw):
    """websockets' sync connect returning the connection (``legacy=True`` where the installed
    version has the flag: websockets 17 deprecates the bare call without it)."""
    import inspect

    from websockets.sync.client import connect

    if "legacy" in inspect.signature(connect).parameters:
        kw["legacy"] = True
    return connect(url, **kw)


class PolicyClient:
    """A synchronous websocket client of dbfly-serve: handshake, act, timeouts, reconnects."""

    def __init__(self, url: str, api_key: "str | None" = None, timeout_s: float = 30.0, connect_timeout_s: float = 10.0,
                 retries: int = 5, backoff_s: float = 0.2, backoff_max_s: float = 5.0, max_message_mb: float = 8.0,
                 check_handshake: "Callable[[dict], None] | None" = None):
        self.url, self.api_key = url, api_key
        self.timeout_s, self.connect_timeout_s = float(timeout_s), float(connect_timeout_s)
        self.retries, self.backoff_s, self.backoff_max_s = int(retries), float(backoff_s), float(backoff_max_s)
        self.max_bytes = int(max_message_mb * 2**20)
        self.check_handshake = check_handshake
        self.handshake: "dict | None" = None
        self.stats: Counter = Counter()
        self.last_timing: dict = {}
        self._ws = None
        self._ids = itertools.count(1)

    # ------------------------------------------------------------------ connection
    def connect(self) -> dict:
        """Open the websocket and say hello; the server's metadata (checked by check_handshake)."""
        self.close()
        headers = {"Authorization": f"Bearer {self.api_key}"} if self.api_key else None
        ws = open_ws(self.url, additional_headers=headers, open_timeout=self.connect_timeout_s,
                     max_size=self.max_bytes, compression=None, close_timeout=1.0)
        try:
            ws.send(pack({"type": "hello", "protocol": PROTOCOL_VERSION}))
            meta = unpack(ws.recv(timeout=self.connect_timeout_s), self.max_bytes)
            if meta.get("type") == "error":
                raise RemoteHandshakeError(f"server refused the handshake ({meta.get('code')}): {meta.get('message')}")
            if meta.get("type") != "hello" or meta.get("protocol") != PROTOCOL_VERSION:
                raise RemoteHandshakeError(f"not a dbfly-serve protocol {PROTOCOL_VERSION} handshake: {str(meta)[:200]}")
            if self.check_handshake is not None:
                self.check_handshake(meta)
        except BaseException:
            ws.close()
            raise
        self._ws, self.handshake = ws, meta
        self.stats["connects"] += 1
        return meta

    def connect_waiting(self, wait_s: float) -> dict:
        """connect(), retried with backoff while the server is down or loading (HTTP 503), up to wait_s."""
        from websockets.exceptions import InvalidStatus

        deadline, attempt = time.monotonic() + wait_s, 0
        while True:
            try:
                return self.connect()
            except (OSError, InvalidStatus) as e:
                if isinstance(e, InvalidStatus) and e.response.status_code != 503:
                    raise RemoteError(f"http_{e.response.status_code}", e.response.body.decode(errors="replace").strip()) from None
                if time.monotonic() >= deadline:
                    raise RemoteUnavailable(f"{self.url}: not ready within {wait_s} s ({type(e).__name__}: {e})") from None
                self.stats["connect_waits"] += 1
                self._backoff(min(attempt, 4))
                attempt += 1

    def close(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:  # noqa: BLE001 - closing a broken socket
                pass
            self._ws = None

    def _backoff(self, attempt: int) -> None:
        delay = min(self.backoff_max_s, self.backoff_s * 2**attempt) * random.uniform(0.5, 1.0)  # jitter: no herd
        time.sleep(delay)

    # ------------------------------------------------------------------ requests
    def _roundtrip(self, items: list[dict]):
        if self._ws is None:
            if self.stats["connects"]:
                self.stats["reconnects"] += 1
            try:
                self.connect()
            except TimeoutError as e:  # opening timed out: retried as a lost connection, not a reply timeout
                raise ConnectionError(f"connecting timed out: {e}") from None
        rid = next(self._ids)
        self._ws.send(pack({"type": "act", "id": rid, "items": items}))
        deadline = time.monotonic() + self.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            reply = unpack(self._ws.recv(timeout=left), self.max_bytes)
            if reply.get("id") == rid or (reply.get("type") == "error" and reply.get("id") is None):
                return reply
            self.stats["stale_replies"] += 1  # a late answer to a request that timed out earlier

    def act(self, items: list[dict]) -> list[dict]:
        """STEP maps -> the reply's decisions (dicts); RemoteTimeout / RemoteUnavailable / RemoteError."""
        from websockets.exceptions import ConnectionClosed, InvalidStatus, InvalidURI

        self.stats["requests"] += 1
        for attempt in range(self.retries + 1):
            try:
                t0 = time.perf_counter()
                reply = self._roundtrip(items)
                self.last_timing = {"roundtrip_ms": 1e3 * (time.perf_counter() - t0), **(reply.get("timing") or {})}
            except TimeoutError:
                self.stats["timeouts"] += 1
                self.close()  # a late reply must not be read as the answer to the next request
                raise RemoteTimeout(f"no reply from {self.url} within {self.timeout_s} s") from None
            except InvalidStatus as e:
                status = e.response.status_code
                self.stats[f"refused_http_{status}"] += 1
                if status != 503:  # 401 (key), 404: retrying cannot help
                    raise RemoteError(f"http_{status}", e.response.body.decode(errors="replace").strip()) from None
                self._retry(attempt, f"HTTP 503 {e.response.body.decode(errors='replace').strip()}")
                continue
            except InvalidURI:
                raise
            except (ConnectionClosed, OSError) as e:
                self.close()
                self.stats["connection_lost"] += 1
                self._retry(attempt, f"{type(e).__name__}: {e}")
                continue
            if reply.get("type") == "error":
                if reply.get("code") in ("busy", "shutting_down"):
                    self.stats[f"retried_{reply['code']}"] += 1
                    self._retry(attempt, reply.get("message", ""))
                    continue
                raise RemoteError(str(reply.get("code")), str(reply.get("message")))
            if reply.get("type") != "result":
                raise WireError("bad_reply", f"expected a result, got type {reply.get('type')!r}")
            return reply.get("decisions")
        raise RemoteUnavailable(f"{self.url}: no answer after {self.retries} retries")

    def _retry(self, attempt: int, why: str) -> None:
        if attempt >= self.retries:
            return
        self.stats["retries"] += 1
        log.warning("%s: %s; retry %d of %d", self.url, why, attempt + 1, self.retries)
        self._backoff(attempt)


class RemotePolicy:
    """A Policy served by dbfly-serve. The handshake must name the run's variant (fields, corridor,
    stops) and, when ``render_size`` is given, the size the views are rendered at; a mismatch
    refuses the run at construction (and, after a reconnect, every step until it is fixed)."""

    def __init__(self, url: str, variant=None, render_size: "int | None" = None, timeout_s: float = 30.0,
                 connect_timeout_s: float = 10.0, retries: int = 5, backoff_s: float = 0.2, backoff_max_s: float = 5.0,
                 image_encoding: str = "raw", api_key_env: "str | None" = "DBFLY_SERVE_API_KEY",
                 api_key_file: "str | None" = None, check_variant: bool = True, max_message_mb: float = 8.0,
                 wait_ready_s: float = 120.0):
        self.variant = _as_variant(variant)
        self.render_size, self.encoding, self.check_variant = render_size, image_encoding, bool(check_variant)
        self.client = PolicyClient(url, api_key_from(api_key_env, api_key_file), timeout_s, connect_timeout_s, retries,
                                   backoff_s, backoff_max_s, max_message_mb, check_handshake=self._check)
        meta = self.client.connect_waiting(wait_ready_s)  # a server still loading its model answers 503
        self.name = f"remote[{meta.get('policy')}]"
        self.stats = self.client.stats
        log.info("connected to %s: %s, variant %s, model %s", url, meta.get("policy"),
                 (meta.get("variant") or {}).get("name"), meta.get("model"))

    def _check(self, meta: dict) -> None:
        mine, theirs = variant_summary(self.variant), meta.get("variant")
        if self.check_variant and mine is not None and theirs is not None and mine != theirs:
            raise RemoteHandshakeError(f"the server serves variant {theirs}, this run evaluates {mine}")
        size = meta.get("image_size")
        if self.render_size is not None and size is not None and int(size) != int(self.render_size):
            raise RemoteHandshakeError(f"the server's model takes {size} px views, this run renders {self.render_size} px "
                                       f"(set policy.render_size={size})")

    def identity(self) -> dict:
        """What the server says it serves (policy, variant, model name and content revision, decoding):
        part of the run's fingerprint, so a resume against another served model is refused."""
        meta = self.client.handshake or {}
        return {"served": {k: meta.get(k) for k in ("policy", "variant", "model", "image_size", "decoding",
                                                   "max_new_tokens")}}

    def reset(self, episodes) -> None:
        pass  # stateless on the wire: the server resets an episode on its step 0

    def act(self, batch: Sequence) -> list:
        return decisions_from_wire(self.client.act(steps_of(batch, self.encoding)), len(batch))

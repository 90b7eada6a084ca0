"""The policy server: websockets + msgpack (dbfly.policy.wire), dynamic batching, health and
readiness over HTTP, an API key, and limits on everything a client can make it hold.

Every refusal is a reply (or an HTTP status before the websocket opens) and a counter in
``stats``, shown by /healthz and written by dbfly-serve at exit."""
from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

from .. import __version__
from ..policy.wire import PROTOCOL_VERSION, Limits, WireError, check_act, decode_image, error, pack, step_from, unpack
from .auth import AUTH_HEADER, check_bind, key_matches
from .batcher import Batcher, Busy

log = logging.getLogger("dbfly.serve")
ws_log = logging.getLogger("dbfly.serve.websockets")
ws_log.setLevel(logging.WARNING)  # websockets logs every connection and HTTP reply at INFO; our counters say it


@dataclass
class ServeSettings:
    host: str = "127.0.0.1"
    port: int = 8765  # 0: any free port (tests)
    max_batch: int = 8  # steps per forward
    max_wait_ms: float = 50.0  # how long the oldest request waits for company (only while others may come)
    max_queue: int = 32  # steps waiting; beyond: "busy"
    max_connections: int = 64
    max_inflight_per_connection: int = 4  # requests of one connection being decoded, queued or run
    max_message_mb: float = 8.0
    max_items_per_request: int = 64
    max_image_side: int = 2048
    max_image_pixels: int = 2048 * 2048
    ping_interval_s: "float | None" = 20.0
    open_timeout_s: float = 10.0

    def __post_init__(self):
        bad = [f"serve.{k}={v}" for k, v in asdict(self).items()
               if k.startswith("max_") and not (isinstance(v, (int, float)) and (v >= 0 if k == "max_wait_ms" else v > 0))]
        if bad:
            raise ValueError(f"refused: {', '.join(bad)} (limits must be positive; max_wait_ms >= 0)")

    @property
    def max_bytes(self) -> int:
        return int(self.max_message_mb * 2**20)

    @property
    def limits(self) -> Limits:
        return Limits(self.max_items_per_request, self.max_image_side, self.max_image_pixels)


class _Conn:
    def __init__(self, ws):
        self.ws, self.hello, self.inflight = ws, False, 0
        self.pending = 0  # requests not yet answered by the batcher (decoding, queued or in a forward)
        self.lock = asyncio.Lock()  # one frame at a time from the reply tasks
        self.tasks: set[asyncio.Task] = set()

    async def send(self, obj: dict) -> None:
        async with self.lock:
            await self.ws.send(pack(obj))


class PolicyServer:
    """Start with ``start()`` (a background thread with its own event loop), then hand it the
    policy with ``set_ready(served)``: until then /healthz says "loading", /readyz answers 503
    and websocket connections are refused with 503."""

    def __init__(self, settings: ServeSettings, api_key: "str | None" = None):
        check_bind(settings.host, api_key)
        self.s, self.api_key = settings, api_key
        self.stats: Counter = Counter()
        self.served = None
        self.failed: "str | None" = None
        self.port: "int | None" = None
        self._loop: "asyncio.AbstractEventLoop | None" = None
        self._thread: "threading.Thread | None" = None
        self._started = threading.Event()
        self._start_error: "BaseException | None" = None
        self._stop: "asyncio.Event | None" = None
        self._conns: set = set()
        self._bg: set = set()
        self._inflight = 0  # requests of all connections being decoded, queued or run
        self._decoder = ThreadPoolExecutor(max_workers=4, thread_name_prefix="dbfly-decode")
        self._decoding = 0  # requests being validated / decoded (not yet queued)
        self._clients: set = set()  # connections past the handshake
        self.batcher: "Batcher | None" = None

    # ------------------------------------------------------------------ state
    @property
    def ready(self) -> bool:
        return self.served is not None

    def set_ready(self, served) -> None:
        self.served = served
        self.batcher.act = served.act
        log.info("ready: %s", served.metadata.get("policy"))

    def set_failed(self, message: str) -> None:
        self.failed = message

    def health(self) -> dict:
        status = "ready" if self.ready else "failed" if self.failed else "loading"
        return {"status": status, "policy": self.served.metadata["policy"] if self.served else None,
                "error": self.failed, "connections": len(self._conns),
                "queued_steps": self.batcher.queued_steps if self.batcher else 0, "stats": dict(self.stats)}

    def metadata(self) -> dict:
        return {"type": "hello", "protocol": PROTOCOL_VERSION, "server": "dbfly-serve", "dbfly_version": __version__,
                **self.served.metadata, "image_encodings": ["raw", "png", "jpeg"],
                "limits": {k: v for k, v in asdict(self.s).items() if k.startswith("max_")}}

    # ------------------------------------------------------------------ HTTP before the websocket
    def _http(self, conn, status: int, body: str, kind: str = "text/plain"):
        resp = conn.respond(status, body)
        resp.headers["Content-Type"] = kind
        return resp

    async def _process_request(self, conn, request):
        path = request.path.split("?", 1)[0]
        if path in ("/healthz", "/readyz"):
            ok = path == "/healthz" or self.ready
            return self._http(conn, 200 if ok else 503, json.dumps(self.health()) + "\n", "application/json")
        if path != "/":
            return self._http(conn, 404, "unknown path: the websocket is at /, health at /healthz and /readyz\n")
        if self.api_key is not None and not key_matches(request.headers.get(AUTH_HEADER), self.api_key):
            self.stats["refused:auth"] += 1
            return self._http(conn, 401, "missing or wrong API key (header Authorization: Bearer <key>)\n")
        if not self.ready:
            self.stats["refused:not_ready"] += 1
            return self._http(conn, 503, f"not ready: {self.failed or 'the policy is loading'}\n")
        if len(self._conns) >= self.s.max_connections:
            self.stats["refused:connections"] += 1
            return self._http(conn, 503, f"too many connections (limit {self.s.max_connections})\n")
        self._conns.add(conn)  # counted from here, so that a burst of handshakes cannot pass the limit
        self._spawn(self._forget_when_closed(conn))
        return None

    async def _forget_when_closed(self, conn) -> None:
        await conn.wait_closed()
        self._conns.discard(conn)

    def _spawn(self, coro, owner: "set | None" = None) -> asyncio.Task:
        t = asyncio.get_running_loop().create_task(coro)
        for s in (self._bg, owner) if owner is not None else (self._bg,):
            s.add(t)
            t.add_done_callback(s.discard)
        return t

    # ------------------------------------------------------------------ websocket
    async def _handler(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        conn = _Conn(ws)
        self.stats["connections"] += 1
        try:
            async for raw in ws:
                msg, rid = None, None
                try:
                    msg = unpack(raw, self.s.max_bytes)
                    rid = msg.get("id") if type(msg.get("id")) in (int, str) else None
                    await self._dispatch(conn, msg, rid)
                except WireError as e:
                    self.stats[f"error:{e.code}"] += 1
                    await conn.send(error(e.code, e.message, rid))
        except ConnectionClosed:
            pass
        finally:
            self._clients.discard(conn)
            for t in list(conn.tasks):  # a client gone mid-request: its queued steps are not computed
                if not t.done():
                    t.cancel()
                    self.stats["cancelled:disconnected"] += 1
            if self.batcher is not None:
                self.batcher.poke()

    async def _dispatch(self, conn: _Conn, msg: dict, rid) -> None:
        kind = msg["type"]
        if kind == "hello":
            if msg.get("protocol") != PROTOCOL_VERSION:
                raise WireError("unsupported_protocol", f"this server speaks protocol {PROTOCOL_VERSION}, "
                                                        f"the client {msg.get('protocol')!r}")
            conn.hello = True
            self._clients.add(conn)
            await conn.send(self.metadata())
        elif kind == "act":
            if not conn.hello:
                raise WireError("no_handshake", "send {'type': 'hello', 'protocol': %d} first" % PROTOCOL_VERSION)
            items = check_act(msg, self.s.limits)
            self.served.check(items)
            if conn.inflight >= self.s.max_inflight_per_connection:
                raise WireError("busy", f"{conn.inflight} requests of this connection in flight "
                                        f"(limit {self.s.max_inflight_per_connection})")
            conn.inflight += 1
            conn.pending += 1
            self._inflight += 1
            self.stats["inflight_peak"] = max(self.stats["inflight_peak"], self._inflight)
            self._spawn(self._act(conn, rid, items), conn.tasks)
        else:
            raise WireError("bad_request", f"unknown message type {kind!r}: expected 'hello' or 'act'")

    def _expected(self) -> int:
        """Requests that may still join the batch being gathered (see Batcher)."""
        return self._decoding + sum(1 for c in self._clients if c.pending == 0)

    async def _decode(self, items: list) -> "tuple[list, float, float]":
        """(steps, decode ms, resize ms): every view decoded in parallel off the event loop (PIL releases
        the GIL: two 1024 px PNGs cost one decode's time on two cores), then resized to the model's input
        size (the resize a local policy does inside act; done here so that queued requests hold small arrays)."""
        loop, lim, size = asyncio.get_running_loop(), self.s.limits, self.served.image_size
        t0 = time.perf_counter()
        views = await asyncio.gather(*[loop.run_in_executor(self._decoder, decode_image, it[k], f"items[{i}].{k}", lim)
                                       for i, it in enumerate(items) for k in ("front", "down")])
        t1 = time.perf_counter()
        if size is not None:
            from ..model.loading import resize_views

            views = await asyncio.gather(*[loop.run_in_executor(self._decoder, lambda v=v: resize_views([v], size)[0])
                                           for v in views])
        t2 = time.perf_counter()
        steps = [step_from(it, views[2 * i], views[2 * i + 1]) for i, it in enumerate(items)]
        return steps, 1e3 * (t1 - t0), 1e3 * (t2 - t1)

    async def _act(self, conn: _Conn, rid, items: list) -> None:
        from websockets.exceptions import ConnectionClosed

        t0 = time.perf_counter()
        try:
            reply = await self._answer(conn, rid, items, t0)
            await conn.send(reply)
            self.stats["results" if reply["type"] == "result" else f"error:{reply['code']}"] += 1
        except ConnectionClosed:
            self.stats["replies_dropped:disconnected"] += 1
        finally:
            conn.inflight -= 1
            self._inflight -= 1

    async def _answer(self, conn: _Conn, rid, items: list, t0: float) -> dict:
        answered = [False]

        def done():  # the client may send again: the batcher now expects it (before the reply is even sent)
            if not answered[0]:
                answered[0] = True
                conn.pending -= 1

        try:
            return await self._answer_pending(rid, items, t0, done)
        finally:
            done()

    async def _answer_pending(self, rid, items: list, t0: float, done) -> dict:
        self._decoding += 1
        try:
            steps, decode_ms, resize_ms = await self._decode(items)
        except WireError as e:
            return error(e.code, e.message, rid)
        finally:
            self._decoding -= 1
        try:
            decisions, timing = await self.batcher.submit(steps, on_done=done)
        except Busy as e:
            return error("busy", str(e), rid, retry_after_ms=max(10.0, self.s.max_wait_ms))
        except ConnectionAbortedError as e:
            return error("shutting_down", str(e), rid)
        except Exception as e:  # noqa: BLE001 - the policy failed on this batch: said, counted, server goes on
            return error("policy_error", f"{type(e).__name__}: {e}", rid)
        timing.update(decode_ms=decode_ms, resize_ms=resize_ms, server_ms=1e3 * (time.perf_counter() - t0))
        return {"type": "result", "id": rid, "decisions": [d.to_dict() for d in decisions], "timing": timing}

    # ------------------------------------------------------------------ life
    async def _main(self) -> None:
        from websockets.asyncio.server import serve

        self._stop = asyncio.Event()
        self.batcher = Batcher(self.served.act if self.served else None, self.s.max_batch, self.s.max_wait_ms,
                               self.s.max_queue, self.stats, expected=self._expected)
        self.batcher.start()
        try:
            # websockets closes a frame over max_size with 1009 "message too big"; no compression: the
            # views are raw or already compressed, and deflate would cost CPU (and inflate unchecked bombs)
            async with serve(self._handler, self.s.host, self.s.port, process_request=self._process_request,
                             max_size=self.s.max_bytes, max_queue=2, compression=None, server_header=None,
                             ping_interval=self.s.ping_interval_s, open_timeout=self.s.open_timeout_s,
                             logger=ws_log) as server:
                self.port = server.sockets[0].getsockname()[1]
                self._started.set()
                await self._stop.wait()
        except BaseException as e:
            self._start_error = e
            self._started.set()
            raise
        finally:
            await self.batcher.stop()
            self._decoder.shutdown(wait=False, cancel_futures=True)
            for t in list(self._bg):
                t.cancel()

    def start(self, timeout_s: float = 30.0) -> int:
        """Listen (in a background thread); the bound port."""
        self._thread = threading.Thread(target=self._thread_main, name="dbfly-serve", daemon=True)
        self._thread.start()
        if not self._started.wait(timeout_s):
            raise TimeoutError(f"the server did not start within {timeout_s} s")
        if self._start_error is not None:
            raise self._start_error
        return self.port

    def _thread_main(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._main())
        except BaseException:  # noqa: BLE001 - reported to start() through _start_error
            pass
        finally:
            self._loop.close()

    def stop(self, timeout_s: float = 10.0) -> None:
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout_s)

"""Helpers of the dbfly-serve tests: in-process servers on loopback, raw clients, crafted frames."""
from __future__ import annotations

import struct
import subprocess
import sys
import threading
import time
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from dbfly.policy.baselines import FixedPolicy
from dbfly.policy.remote import open_ws
from dbfly.policy.wire import encode_item, pack, unpack
from dbfly.serve.served import ServedPolicy
from dbfly.serve.server import PolicyServer, ServeSettings

MAX = 8 * 2**20


@contextmanager
def running_server(policy=None, api_key=None, variant=None, **settings):
    """A PolicyServer on 127.0.0.1 (any free port) serving ``policy`` (FixedPolicy by default)."""
    srv = PolicyServer(ServeSettings(port=settings.pop("port", 0), **settings), api_key=api_key)
    port = srv.start()
    if policy is not False:
        srv.set_ready(ServedPolicy(policy or FixedPolicy(), variant))
    try:
        yield srv, f"ws://127.0.0.1:{port}"
    finally:
        srv.stop()


def view(seed: int = 0, size: int = 32) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (size, size, 3), dtype=np.uint8)


def item(seed: int = 0, size: int = 32, encoding: str = "raw", step: int = 1, **over) -> dict:
    it = encode_item(f"ep{seed}", step, "Fly to the red house", "front", "corridor_centered", view(seed, size),
                     view(seed + 100, size), encoding=encoding)
    it.update(over)
    return it


@contextmanager
def raw_ws(url: str, hello: bool = True, headers=None, **kw):
    """A bare websockets sync connection (no retries), after the handshake when ``hello``."""
    ws = open_ws(url, additional_headers=headers, compression=None, max_size=MAX, open_timeout=5, **kw)
    try:
        if hello:
            ws.send(pack({"type": "hello", "protocol": 1}))
            assert unpack(ws.recv(timeout=5), MAX)["type"] == "hello"
        yield ws
    finally:
        ws.close()


def ask(ws, msg, timeout: float = 10.0) -> dict:
    ws.send(msg if isinstance(msg, (bytes, str)) else pack(msg))
    return unpack(ws.recv(timeout=timeout), MAX)


def act_msg(rid=1, items=None) -> dict:
    return {"type": "act", "id": rid, "items": items if items is not None else [item()]}


def png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header claims width x height but whose pixel data is one tiny row: a
    decompression bomb's shape, without the bytes (the server must refuse it by its header)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 7)) + chunk(b"IEND", b"")


class SlowPolicy(FixedPolicy):
    """FixedPolicy that sleeps ``delay`` seconds per act (the first ``slow_calls`` calls only when given)."""

    def __init__(self, delay: float, slow_calls: "int | None" = None):
        super().__init__()
        self.delay, self.slow_calls, self.calls = delay, slow_calls, 0
        self.lock = threading.Lock()

    def act(self, batch):
        with self.lock:
            self.calls += 1
            slow = self.slow_calls is None or self.calls <= self.slow_calls
        if slow:
            time.sleep(self.delay)
        return super().act(batch)


def start_serve(args, cwd, env, timeout_s: float = 60.0):
    """dbfly-serve in a subprocess (output to a file: a full pipe would block it); (process, url, log)."""
    log = Path(cwd) / f"serve-{time.monotonic_ns()}.log"
    proc = subprocess.Popen([sys.executable, "-m", "dbfly.cli.serve", "serve.port=0", *args], cwd=cwd, env=env,
                            stdout=open(log, "w"), stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        for line in log.read_text().splitlines():
            if line.startswith("dbfly-serve: listening on "):
                return proc, line.split("listening on ")[1].split()[0], log
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("dbfly-serve did not start:\n" + log.read_text())

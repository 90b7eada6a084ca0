"""Dynamic batching: requests from any client are gathered for up to ``max_wait_ms`` (from the
oldest one's arrival) or until ``max_batch`` steps are waiting, then answered by one batched
``act`` run on a single worker thread (the event loop keeps serving sockets and /healthz).
It waits only while a request may still come: ``expected()`` (the server's count of clients
with nothing in flight plus requests being decoded) at 0 means nobody else can join, so a lone
client is never delayed by the batching window.

The queue is bounded in steps (``max_queue``): a request that does not fit is refused at once
with :class:`Busy` (the client's "busy" reply), never buffered without bound."""
from __future__ import annotations

import asyncio
import time
from collections import Counter, deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Sequence


class Busy(Exception):
    """The queue has no room for the request (nothing was queued)."""


@dataclass
class _Pending:
    steps: Sequence
    future: asyncio.Future
    on_done: "Callable[[], None] | None" = None  # called as the answer is set (before its reply is sent)
    enqueued: float = field(default_factory=time.perf_counter)

    def settle(self, result=None, exc: "BaseException | None" = None) -> None:
        if self.on_done is not None:
            self.on_done()
            self.on_done = None
        if self.future.done():
            return
        if exc is not None:
            self.future.set_exception(exc)
        else:
            self.future.set_result(result)


class Batcher:
    def __init__(self, act: Callable[[list], list], max_batch: int, max_wait_ms: float, max_queue: int,
                 stats: Counter | None = None, expected: Callable[[], int] | None = None):
        if max_batch < 1 or max_queue < 1 or max_wait_ms < 0:
            raise ValueError(f"need max_batch >= 1, max_queue >= 1, max_wait_ms >= 0 "
                             f"(got {max_batch}, {max_queue}, {max_wait_ms})")
        self.act, self.max_batch, self.max_wait = act, int(max_batch), float(max_wait_ms) / 1e3
        self.max_queue = int(max_queue)
        self.expected = expected or (lambda: 1)
        self.stats = stats if stats is not None else Counter()
        self._queue: deque[_Pending] = deque()
        self._queued = 0  # steps waiting (not yet in a running batch)
        self._wake: asyncio.Event | None = None
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dbfly-act")  # one forward at a time
        self._task: asyncio.Task | None = None

    @property
    def queued_steps(self) -> int:
        return self._queued

    def start(self) -> None:
        self._wake = asyncio.Event()
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        while self._queue:  # what was never run is answered, not dropped silently
            self._queue.popleft().settle(exc=ConnectionAbortedError("server shutting down"))
        self._worker.shutdown(wait=False, cancel_futures=True)

    def submit(self, steps: Sequence, on_done: "Callable[[], None] | None" = None) -> asyncio.Future:
        """Queue one request's steps; its future gives (decisions, timing). Busy when full (on_done
        not called); else ``on_done()`` runs the moment the answer (or error) is set."""
        n = len(steps)
        if self._queued + n > self.max_queue:
            raise Busy(f"queue full ({self._queued} of {self.max_queue} steps waiting)")
        fut = asyncio.get_running_loop().create_future()
        self._queue.append(_Pending(steps, fut, on_done))
        self._queued += n
        self.stats["queue_peak_steps"] = max(self.stats["queue_peak_steps"], self._queued)
        self._wake.set()
        return fut

    def poke(self) -> None:
        """Re-check the gathering condition (a client's state changed)."""
        if self._wake is not None:
            self._wake.set()

    def _take(self) -> list[_Pending]:
        """Whole requests, oldest first, up to max_batch steps (always at least one request)."""
        taken, total = [], 0
        while self._queue and (not taken or total + len(self._queue[0].steps) <= self.max_batch):
            p = self._queue.popleft()
            taken.append(p)
            total += len(p.steps)
            self._queued -= len(p.steps)
        return taken

    async def _gather(self) -> None:
        """Wait until max_batch steps are queued or the oldest request has waited max_wait."""
        while self._queued < self.max_batch and self.expected() > 0:
            left = self._queue[0].enqueued + self.max_wait - time.perf_counter()
            if left <= 0:
                return
            self._wake.clear()
            try:
                await asyncio.wait_for(self._wake.wait(), left)
            except TimeoutError:
                return

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if not self._queue:
                self._wake.clear()
                await self._wake.wait()
                continue
            await self._gather()
            batch = []
            for p in self._take():
                if p.future.cancelled():  # its client went away while it waited
                    p.settle()
                else:
                    batch.append(p)
            if not batch:
                continue
            steps = [s for p in batch for s in p.steps]
            t0 = time.perf_counter()
            try:
                decisions = await loop.run_in_executor(self._worker, self._act_chunked, steps)
                err = None
            except Exception as e:  # noqa: BLE001 - a failing policy answers its batch with an error, the server goes on
                decisions, err = None, e
                self.stats["policy_errors"] += 1
            t1 = time.perf_counter()
            self.stats["batches"] += 1
            self.stats["steps"] += len(steps)
            i = 0
            for p in batch:
                n = len(p.steps)
                timing = {"queue_ms": 1e3 * (t0 - p.enqueued), "inference_ms": 1e3 * (t1 - t0), "batch_steps": len(steps)}
                p.settle(exc=err) if err is not None else p.settle((decisions[i:i + n], timing))
                i += n

    def _act_chunked(self, steps: list) -> list:
        """One policy call per max_batch steps (a single request may carry more)."""
        out = []
        for k in range(0, len(steps), self.max_batch):
            chunk = steps[k:k + self.max_batch]
            res = list(self.act(chunk))
            if len(res) != len(chunk):
                raise RuntimeError(f"policy returned {len(res)} decisions for {len(chunk)} steps")
            out += res
        return out

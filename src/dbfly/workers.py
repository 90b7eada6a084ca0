"""Forked worker pools whose workers end when their pool ends them.

Leaving a ``with Pool(...)`` block calls ``Pool.terminate()``, which sends each worker SIGTERM and then waits for
it. A forked worker inherits its parent's SIGTERM handler (Lightning's "Bypassing SIGTERM" during a fit, the sweep
callback's, MLflow's), and a handler that does not exit leaves the worker alive and the parent waiting for it for
ever: on 2026-12-17 a DAgger round's render prefetch hung a training job so for 17 minutes. The workers of
:func:`fork_pool` put SIGTERM back to its default before anything else, so that terminate() ends them.
"""
from __future__ import annotations

import multiprocessing as mp
import signal

__all__ = ["fork_pool"]


def _worker_start(initializer=None, initargs=()) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler is not the worker's
    if initializer is not None:
        initializer(*initargs)


def fork_pool(processes: int, initializer=None, initargs=()):
    """A ``multiprocessing`` pool of `processes` forked workers that SIGTERM ends, whatever the parent's handler."""
    return mp.get_context("fork").Pool(int(processes), initializer=_worker_start,
                                       initargs=(initializer, tuple(initargs)))

"""Forked pools end their workers whatever SIGTERM handler the parent has (dbfly.workers).

Each case runs in its own process group, so that a hung pool fails the test by its timeout (and its workers are
killed) instead of hanging the suite. The control is a plain fork pool under the same handler, which hangs: that is
the bug fork_pool mends (a DAgger round's prefetch under Lightning's "Bypassing SIGTERM" handler)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import signal, sys
    signal.signal(signal.SIGTERM, lambda *_: None)  # a parent handler that does not exit, as Lightning's in a fit
    if sys.argv[1] == "fork_pool":
        from dbfly.workers import fork_pool
        pool = fork_pool(2)
    else:
        import multiprocessing as mp
        pool = mp.get_context("fork").Pool(2)
    if sys.argv[2] == "busy":  # leave the block while the workers are at work: the parent's terminate() takes the
        import time            # task queue's lock, so a worker that survives its SIGTERM waits for it for ever
        with pool:
            time.sleep(0.5)  # the workers are up
            pool.map_async(time.sleep, [2.0] * 4)
            time.sleep(0.2)  # and asleep in their tasks
        print("left")
    else:
        with pool:  # leaving the block: terminate() -> SIGTERM to each worker, then join
            done = pool.map(abs, range(-20, 0))
        print(sum(done))
""")


def _run(kind: str, when: str, timeout: float) -> "subprocess.CompletedProcess | None":
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, kind, when], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
        return subprocess.CompletedProcess(p.args, p.returncode, out, err)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)  # the main process and its stuck workers
        p.communicate()
        return None


def test_fork_pool_ends_its_workers_under_a_parent_sigterm_handler():
    for when, printed in (("done", "210"), ("busy", "left")):  # 210 = 20 + 19 + ... + 1: the work was done too
        r = _run("fork_pool", when, timeout=60)
        assert r is not None, f"fork_pool's block did not end ({when}): a worker survived its SIGTERM"
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.strip() == printed


@pytest.mark.skipif(sys.platform != "linux", reason="fork pools are the Linux path")
def test_a_plain_fork_pool_hangs_under_that_handler():
    assert _run("plain", "busy", timeout=5) is None  # the control: without the reset, terminate() waits for ever

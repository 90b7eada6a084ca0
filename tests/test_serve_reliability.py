"""dbfly-serve under faults, each bounded in count and time, on loopback only: malformed msgpack, an
oversized frame, a client gone mid-request, 64 clients at once against a small queue, a reply
timeout during an evaluation, and the server restarted during an evaluation. (Wrong schemas and
wrong or missing keys: test_serve_protocol.py.)"""
import json
import threading
import time

import msgpack
import pytest
from serve_helpers import SlowPolicy, act_msg, ask, item, raw_ws, running_server

from dbfly.evaluation.rollout import EvalSettings
from dbfly.evaluation.runner import evaluate
from dbfly.policy.baselines import FixedPolicy
from dbfly.policy.remote import RemotePolicy
from dbfly.policy.wire import pack
from dbfly.serve.served import ServedPolicy
from dbfly.serve.server import PolicyServer, ServeSettings
from dbfly.sim.procedural import ProceduralSimulator


def _health(srv) -> dict:
    return srv.health()


def test_malformed_msgpack_answered_and_connection_survives():
    bad = [b"\xc1", b"\x93\x01", pack({"type": "act"}) + b"junk", msgpack.packb({"type": msgpack.ExtType(5, b"p")}),
           pack([1, 2, 3]), "a text frame"]
    with running_server() as (srv, url), raw_ws(url) as ws:
        for frame in bad:
            r = ask(ws, frame)
            assert r["type"] == "error" and r["code"] in ("bad_msgpack", "bad_request", "bad_message") and r["message"], r
        assert ask(ws, act_msg(9))["type"] == "result"
    assert sum(v for k, v in srv.stats.items() if k.startswith("error:")) == len(bad)


def test_oversized_frame_closes_only_its_connection():
    from websockets.exceptions import ConnectionClosed

    with running_server(max_message_mb=0.05) as (srv, url):
        with raw_ws(url) as ws:
            ws.send(pack(act_msg(1, [item(size=128)])))  # ~100 KB > 51 KB
            with pytest.raises(ConnectionClosed) as e:
                ws.recv(timeout=5)
            assert e.value.rcvd is not None and e.value.rcvd.code == 1009  # "message too big"
        with raw_ws(url) as ws:  # the server goes on
            assert ask(ws, act_msg(2))["type"] == "result"


def test_client_gone_mid_request_is_counted_and_the_server_goes_on():
    pol = SlowPolicy(0.3)
    with running_server(pol) as (srv, url):
        with raw_ws(url) as ws:
            ws.send(pack(act_msg(1)))
            time.sleep(0.05)
        with raw_ws(url) as other:
            ws_ok = ask(other, act_msg(2))
        assert ws_ok["type"] == "result"
        deadline = time.time() + 5
        while time.time() < deadline and not (srv.stats["replies_dropped:disconnected"] + srv.stats["cancelled:disconnected"]):
            time.sleep(0.05)
        assert srv.stats["replies_dropped:disconnected"] + srv.stats["cancelled:disconnected"] == 1
        assert _health(srv)["status"] == "ready" and _health(srv)["queued_steps"] == 0


def test_64_clients_at_once_every_request_answered_or_busy():
    """64 connections send one request each at the same moment into a queue of 8 steps: each gets a
    result or an explicit "busy"; none is lost; the queue never holds more than its bound."""
    n, queue = 64, 8
    replies, errors = [None] * n, []
    barrier = threading.Barrier(n)

    def client(i):
        try:
            with raw_ws(url) as ws:
                barrier.wait(timeout=20)
                replies[i] = ask(ws, act_msg(i, [item(i % 4)]), timeout=30)
        except Exception as e:  # noqa: BLE001 - collected, the test fails on any
            errors.append(repr(e))

    with running_server(SlowPolicy(0.02), max_queue=queue, max_batch=4, max_connections=n) as (srv, url):
        threads = [threading.Thread(target=client, args=(i,)) for i in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        stats = dict(srv.stats)
    assert not errors, errors[:3]
    kinds = [r["type"] if r["type"] == "result" else r["code"] for r in replies]
    assert set(kinds) <= {"result", "busy"} and kinds.count("result") >= queue
    assert [r["id"] for r in replies] == list(range(n))  # each answer to its own request
    assert stats["results"] == kinds.count("result") and stats.get("error:busy", 0) == kinds.count("busy")
    assert stats["queue_peak_steps"] <= queue and stats["steps"] == kinds.count("result")
    assert stats["inflight_peak"] <= n


def _remote_eval(tiny_bench, url, out, **client):
    pol = RemotePolicy(url, backoff_s=0.05, backoff_max_s=0.2, **client)
    metrics = evaluate(pol, lambda: ProceduralSimulator(image_size=32), tiny_bench, ["test"], out,
                       EvalSettings(batch_size=3, max_steps=6, rerun="none"), progress=False, n_boot=50)
    return pol, metrics, [json.loads(line) for line in (out / "records" / "test.jsonl").read_text().splitlines()]


def test_reply_timeout_is_a_policy_fault_and_the_run_goes_on(tiny_bench, tmp_path):
    with running_server(SlowPolicy(0.6, slow_calls=1)) as (srv, url):
        pol, metrics, recs = _remote_eval(tiny_bench, url, tmp_path / "run", timeout_s=0.25)
    # the first batch times out; the next one may too while the server still finishes the slow one
    n = pol.stats["timeouts"]
    assert 1 <= n <= 2 and pol.stats["reconnects"] == n
    faults = [r["policy_faults"] for r in recs if r["policy_faults"]]
    assert all(set(f) == {"exception:RemoteTimeout"} for f in faults) and sum(sum(f.values()) for f in faults) == 3 * n
    assert len(recs) == len({r["id"] for r in recs}) == metrics["test"]["N"] == 6


def test_server_restarted_during_an_evaluation(tiny_bench, tmp_path):
    """The server goes away after its 3rd batch and a new one comes up on the same port: the client
    reconnects and resends; every episode ends in the records once, as flown without a restart."""
    local = evaluate(FixedPolicy(), lambda: ProceduralSimulator(image_size=32), tiny_bench, ["test"], tmp_path / "local",
                     EvalSettings(batch_size=3, max_steps=6, rerun="none"), progress=False, n_boot=50)
    hit = threading.Event()

    class Tripwire(FixedPolicy):
        calls = 0

        def act(self, batch):
            Tripwire.calls += 1
            if Tripwire.calls == 3:
                hit.set()
                time.sleep(0.2)  # the reply is still pending when the server stops
            return super().act(batch)

    first = PolicyServer(ServeSettings(port=0))
    port = first.start()
    first.set_ready(ServedPolicy(Tripwire()))
    servers = [first]

    def restart():
        hit.wait(30)
        first.stop()
        time.sleep(0.3)  # down for a while: connection refused meanwhile
        again = PolicyServer(ServeSettings(port=port))
        again.start()
        again.set_ready(ServedPolicy(FixedPolicy()))
        servers.append(again)

    threading.Thread(target=restart, daemon=True).start()
    try:
        pol, metrics, recs = _remote_eval(tiny_bench, f"ws://127.0.0.1:{port}", tmp_path / "remote", retries=10)
    finally:
        for s in servers:
            s.stop()
    assert len(servers) == 2 and pol.stats["reconnects"] >= 1 and pol.stats["connection_lost"] >= 1
    assert len(recs) == len({r["id"] for r in recs}) == 6 and not any(r["policy_faults"] for r in recs)
    local_recs = [json.loads(x) for x in (tmp_path / "local" / "records" / "test.jsonl").read_text().splitlines()]
    assert recs == local_recs
    assert metrics["test"]["SR"] == local["test"]["SR"]

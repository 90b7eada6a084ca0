"""dbfly-serve's protocol: handshake, act, schema validation with clear errors, limits, API keys,
readiness (in-process servers on loopback, a baseline policy; fast)."""
import json
import os
import threading
import urllib.error
import urllib.request

import msgpack
import numpy as np
import pytest
from serve_helpers import MAX, act_msg, ask, item, png_header_only, raw_ws, running_server, view

from dbfly.policy.baselines import FixedPolicy
from dbfly.decision import Decision
from dbfly.policy.remote import PolicyClient, RemoteError, RemoteHandshakeError, RemotePolicy
from dbfly.policy.wire import Limits, WireError, decode_image, encode_image, pack, unpack
from dbfly.serve.auth import ServeConfigError, check_bind, key_matches, load_api_key
from dbfly.serve.server import PolicyServer, ServeSettings
from dbfly.variants import get_variant

KEY = "k" * 24


def _http(url: str) -> "tuple[int, dict]":
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def test_handshake_act_and_timings():
    with running_server() as (srv, url), raw_ws(url, hello=False) as ws:
        meta = ask(ws, {"type": "hello", "protocol": 1})
        assert meta["type"] == "hello" and meta["protocol"] == 1 and meta["policy"] == "fixed"
        assert meta["limits"]["max_message_mb"] == 8.0 and set(meta["image_encodings"]) == {"raw", "png", "jpeg"}
        for enc in ("raw", "png", "jpeg"):
            r = ask(ws, act_msg(7, [item(0, encoding=enc), item(1, encoding=enc)]))
            assert r["type"] == "result" and r["id"] == 7 and len(r["decisions"]) == 2
            d = Decision.from_dict(r["decisions"][0])
            assert d == FixedPolicy().act([None])[0]
            assert {"queue_ms", "inference_ms", "decode_ms", "resize_ms", "server_ms", "batch_steps"} <= set(r["timing"])
    assert srv.stats["results"] == 3


def test_images_round_trip_exactly():
    im = view(3, 48)
    lim = Limits()
    for enc in ("raw", "png"):
        assert np.array_equal(decode_image(msgpack.unpackb(pack(encode_image(im, enc))), "x", lim), im)


@pytest.mark.parametrize("mutate, code, words", [
    (lambda m: m["items"][0].pop("prior"), "bad_request", "missing keys ['prior']"),
    (lambda m: m["items"][0].update(prior="north"), "bad_request", "items[0].prior"),
    (lambda m: m["items"][0].update(step=-1), "bad_request", "items[0].step"),
    (lambda m: m["items"][0].update(extra=1), "bad_request", "unknown keys ['extra']"),
    (lambda m: m["items"][0].update(corridor_state="sideways"), "bad_request", "items[0].corridor_state"),
    (lambda m: m["items"][0]["front"].update(shape=[32, 32, 4]), "bad_request", "items[0].front.shape"),
    (lambda m: m["items"][0]["down"].update(data=b"123"), "bad_request", "items[0].down.data"),
    (lambda m: m["items"][0]["front"].update(enc="gif"), "bad_request", "items[0].front.enc"),
    (lambda m: m["items"][0].update(pose={"position": [0, 0, float("nan")], "orientation_xyzw": [0, 0, 0, 1]}),
     "bad_request", "pose.position"),
    (lambda m: m.update(items=[]), "bad_request", "items: expected a list of 1..64"),
    (lambda m: m.update(items=[item()] * 65), "bad_request", "items: expected a list of 1..64"),
    (lambda m: m.update(id=[1]), "bad_request", "id:"),
    (lambda m: m.update(type="fly"), "bad_request", "unknown message type 'fly'"),
    (lambda m: m["items"][0]["front"].update(shape=[4096, 1, 3], data=b"\0" * 4096 * 3), "image_too_large", "1x4096"),
    (lambda m: m["items"][0].update(front={"enc": "png", "data": b"\x89PNG garbage"}), "bad_image", "items[0].front"),
    (lambda m: m["items"][0].update(front={"enc": "png", "data": png_header_only(3000, 3000)}), "image_too_large", "3000x3000"),
    (lambda m: m["items"][0].update(front={"enc": "png", "data": png_header_only(30000, 30000)}), "image_too_large", "decompression"),
])
def test_wrong_schema_gets_a_clear_error_and_the_connection_survives(mutate, code, words):
    with running_server() as (srv, url), raw_ws(url) as ws:
        msg = act_msg(5)
        mutate(msg)
        r = ask(ws, msg)
        assert r["type"] == "error" and r["code"] == code and words in r["message"], r
        assert r["id"] == (5 if isinstance(msg.get("id"), int) else None)
        assert ask(ws, act_msg(6))["type"] == "result"  # same connection, next request served
    assert srv.stats[f"error:{code}"] == 1


def test_act_before_handshake_and_wrong_protocol():
    with running_server() as (srv, url), raw_ws(url, hello=False) as ws:
        r = ask(ws, act_msg())
        assert r["code"] == "no_handshake"
        assert ask(ws, {"type": "hello", "protocol": 99})["code"] == "unsupported_protocol"
        assert ask(ws, {"type": "hello", "protocol": 1})["type"] == "hello"
        assert ask(ws, act_msg())["type"] == "result"


def test_corridor_state_required_by_a_corridor_variant():
    class VariantFixed(FixedPolicy):
        variant = get_variant("full")

    with running_server(VariantFixed(), variant=get_variant("full")) as (srv, url), raw_ws(url) as ws:
        r = ask(ws, act_msg(1, [item(corridor_state=None)]))
        assert r["code"] == "bad_request" and "corridor state in the prompt" in r["message"]


def test_api_key_missing_wrong_and_right():
    from websockets.exceptions import InvalidStatus

    with running_server(api_key=KEY) as (srv, url):
        for headers in (None, {"Authorization": "Bearer " + "x" * 24}, {"Authorization": KEY}):
            with pytest.raises(InvalidStatus) as e:
                with raw_ws(url, headers=headers):
                    pass
            assert e.value.response.status_code == 401
        with raw_ws(url, headers={"Authorization": f"Bearer {KEY}"}) as ws:
            assert ask(ws, act_msg())["type"] == "result"
        with pytest.raises(RemoteError, match="http_401"):
            PolicyClient(url, api_key="y" * 20).connect_waiting(1.0)
        assert _http(url.replace("ws", "http") + "/healthz")[0] == 200  # health needs no key, says nothing secret
    assert srv.stats["refused:auth"] == 4


def test_key_comparison_and_bind_rule(tmp_path, monkeypatch):
    assert key_matches(f"Bearer {KEY}", KEY) and not key_matches(f"Bearer {KEY}x", KEY) and not key_matches(None, KEY)
    check_bind("127.0.0.1", None)
    check_bind("localhost", None)
    with pytest.raises(ServeConfigError, match="API key"):
        check_bind("0.0.0.0", None)
    check_bind("0.0.0.0", KEY)
    with pytest.raises(ServeConfigError, match="API key"):
        PolicyServer(ServeSettings(host="0.0.0.0"))
    monkeypatch.delenv("DBFLY_TEST_KEY", raising=False)
    assert load_api_key("DBFLY_TEST_KEY", None) == (None, "none")
    monkeypatch.setenv("DBFLY_TEST_KEY", KEY)
    assert load_api_key("DBFLY_TEST_KEY", None) == (KEY, "$DBFLY_TEST_KEY")
    f = tmp_path / "key"
    f.write_text(KEY + "\n")
    os.chmod(f, 0o644)
    with pytest.raises(ServeConfigError, match="keep one"):
        load_api_key("DBFLY_TEST_KEY", str(f))
    monkeypatch.delenv("DBFLY_TEST_KEY")
    with pytest.raises(ServeConfigError, match="readable by others"):
        load_api_key("DBFLY_TEST_KEY", str(f))
    os.chmod(f, 0o600)
    assert load_api_key("DBFLY_TEST_KEY", str(f))[0] == KEY
    f.write_text("short")
    with pytest.raises(ServeConfigError, match="shorter than 16"):
        load_api_key(None, str(f))


def test_readiness_while_loading_then_ready():
    from websockets.exceptions import InvalidStatus

    with running_server(policy=False) as (srv, url):
        http = url.replace("ws", "http")
        status, body = _http(http + "/healthz")
        assert status == 200 and body["status"] == "loading" and body["policy"] is None
        assert _http(http + "/readyz")[0] == 503
        with pytest.raises(InvalidStatus) as e:
            with raw_ws(url):
                pass
        assert e.value.response.status_code == 503
        from dbfly.serve.served import ServedPolicy

        threading.Timer(0.3, lambda: srv.set_ready(ServedPolicy(FixedPolicy()))).start()
        pol = RemotePolicy(url, wait_ready_s=10, backoff_s=0.05)  # waits through the 503s
        assert pol.name == "remote[fixed]" and pol.stats["connect_waits"] >= 1
        assert _http(http + "/readyz")[0] == 200 and _http(http + "/healthz")[1]["status"] == "ready"


def test_handshake_checked_against_the_run_variant_and_view_size():
    class Sized(FixedPolicy):
        image_size = 128

    with running_server(Sized(), variant=get_variant("full")) as (srv, url):
        assert RemotePolicy(url, variant="full", render_size=128).name == "remote[fixed]"
        with pytest.raises(RemoteHandshakeError, match="wo_corr"):
            RemotePolicy(url, variant="wo_corr")
        with pytest.raises(RemoteHandshakeError, match="render_size=128"):
            RemotePolicy(url, variant="full", render_size=64)


def test_unpack_refuses_ext_types_and_trailing_bytes():
    ext = msgpack.packb({"type": msgpack.ExtType(1, b"x")})
    for bad in (ext, pack({"type": "act"}) + b"\x00", b"\xc1"):
        with pytest.raises(WireError) as e:
            unpack(bad, MAX)
        assert e.value.code == "bad_msgpack"

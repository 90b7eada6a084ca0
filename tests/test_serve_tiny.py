"""The tiny model served: dynamic batching gives the answers of one-at-a-time serving, a remote
evaluation flies the records of a local one, and policy=openai (against the in-repo
OpenAI-compatible test server) decides as the local VLM policy does."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from serve_helpers import running_server, start_serve

from dbfly.data.episode import Episode, Observation, Pose
from dbfly.evaluation.rollout import EvalSettings
from dbfly.evaluation.runner import evaluate
from dbfly.policy.base import StepInput
from dbfly.policy.remote import PolicyClient, RemotePolicy
from dbfly.policy.wire import encode_item
from dbfly.sim.procedural import ProceduralSimulator
from dbfly.variants import get_variant

SIZE = 128  # conf/model/tiny.yaml image_size
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_cache(tmp_path_factory):
    from omegaconf import OmegaConf

    from dbfly.model.tiny import ensure_tiny_model, read_stamp, tiny_hash, tiny_settings

    size = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "model" / "tiny.yaml").size)  # package model
    digest = tiny_hash(tiny_settings(0, SIZE, **size))
    cache = ROOT / ".cache" / "dbfly"  # the project's cache when it holds this model already (a build costs seconds)
    if (read_stamp(cache / f"tiny-qwen3vl-{digest}") or {}).get("hash") != digest:
        cache = tmp_path_factory.mktemp("serve_cache")
    return cache, ensure_tiny_model(cache, seed=0, image_size=SIZE, **size)  # random weights (no pretraining)


@pytest.fixture(scope="module")
def tiny(tiny_cache):
    import torch

    from dbfly.model.loading import load_model_and_processor

    torch.set_num_threads(1)
    return load_model_and_processor(tiny_cache[1])


def _vlm(tiny, **kw):
    from dbfly.policy.vlm import VLMPolicy

    return VLMPolicy(*tiny, "full", image_size=SIZE, decoding="constrained", **kw)


def _steps(n: int):
    rng = np.random.default_rng(1)
    words = ["red house", "white building with a flat roof", "tree by the road", "car"]
    priors = ["front", "down", "front_left", "front_right"]
    out = []
    for i in range(n):
        ep = Episode(f"e{i}", "test", "s", "", f"Fly to the {words[i % 4]}", priors[i % 4], np.zeros(3),
                     np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
        views = [rng.integers(0, 255, (SIZE, SIZE, 3), dtype=np.uint8) for _ in range(2)]
        out.append(StepInput(ep, Observation(*views, Pose(np.zeros(3), np.array([0, 0, 0, 1.0]))), "corridor_centered", 1))
    return out


def _concurrently(url: str, steps) -> list:
    """One client per step, all sending at once; the decisions in step order and the batch sizes seen."""
    out, sizes, barrier = [None] * len(steps), [None] * len(steps), threading.Barrier(len(steps))

    def run(i):
        c = PolicyClient(url)
        c.connect()
        barrier.wait(30)
        it = steps[i]
        out[i] = c.act([encode_item(it.episode.id, it.step, it.episode.instruction, it.episode.prior, it.corridor_state,
                                    it.observation.front, it.observation.down)])[0]
        sizes[i] = c.last_timing["batch_steps"]
        c.close()

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(steps))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    return out, sizes


def test_dynamic_batching_answers_equal_one_at_a_time(tiny):
    pol, steps = _vlm(tiny, max_new_tokens=48), _steps(6)
    with running_server(pol, variant=get_variant("full"), max_batch=6, max_wait_ms=2000) as (srv, url):
        batched, sizes = _concurrently(url, steps)
        assert srv.stats["batches"] == 1 and sizes == [6] * 6  # one forward answered all six clients
    with running_server(pol, variant=get_variant("full"), max_batch=1) as (srv, url):
        single, sizes = _concurrently(url, steps)
        assert srv.stats["batches"] == 6 and sizes == [1] * 6
    assert batched == single
    assert len({d["raw_text"] for d in batched}) > 1  # the inputs do change the answers


def test_remote_evaluation_records_equal_a_local_one(tiny, tiny_bench, tmp_path):
    settings = EvalSettings(batch_size=6, max_steps=2, rerun="none")
    sim = lambda: ProceduralSimulator(image_size=SIZE)  # noqa: E731
    evaluate(_vlm(tiny), sim, tiny_bench, ["test"], tmp_path / "local", settings, progress=False, n_boot=50)
    with running_server(_vlm(tiny), variant=get_variant("full"), max_batch=8) as (srv, url):
        remote = RemotePolicy(url, variant="full", render_size=SIZE)
        evaluate(remote, sim, tiny_bench, ["test"], tmp_path / "remote", settings, progress=False, n_boot=50)
    local, remote_recs = [(tmp_path / d / "records" / "test.jsonl").read_text() for d in ("local", "remote")]
    assert local == remote_recs and len(local.splitlines()) == 6


@pytest.mark.parametrize("guided", ["json_schema", "none"])
def test_openai_policy_against_the_test_server_decides_as_the_local_policy(tiny, guided):
    from dbfly.policy.openai_compat import OpenAIPolicy
    from dbfly.serve.openai_test_server import ChatBackend, start

    steps = _steps(3)
    backend = ChatBackend(*tiny, SIZE)
    httpd, url = start(backend)
    try:
        tokens = 256 if guided == "json_schema" else 24
        pol = OpenAIPolicy(url, "tiny", "full", image_size=SIZE, guided=guided, max_tokens=tokens, concurrency=4)
        remote = pol.act(steps)
    finally:
        httpd.shutdown()
    from dbfly.policy.vlm import VLMPolicy

    local = VLMPolicy(*tiny, "full", SIZE, decoding="constrained" if guided == "json_schema" else "free",
                      max_new_tokens=tokens).act(steps)
    assert remote == local
    assert backend.stats["guided" if guided == "json_schema" else "free"] == 3
    assert pol.stats["decisions"] == 3 and not [k for k in pol.stats if k.startswith("request_failed")]
    if guided == "json_schema":
        assert all(d.parse_ok for d in remote)
    else:  # random weights, free decoding: the released parser's fallbacks, counted on each decision
        assert all(not d.parse_ok and d.fallbacks for d in remote)


def test_openai_request_failure_is_a_counted_fallback():
    from dbfly.policy.openai_compat import OpenAIPolicy

    pol = OpenAIPolicy("http://127.0.0.1:9/v1", "none", "full", retries=0, timeout_s=2)  # nothing listens on port 9
    d = pol.act(_steps(1))[0]
    assert not d.parse_ok and d.reason == "request_failed:APIConnectionError" and d.stop is False
    assert pol.stats["request_failed:APIConnectionError"] == 1


@pytest.mark.slow
def test_cli_remote_evaluation_equals_local_vlm(tiny_cache, tiny_bench, tmp_path):
    """dbfly-serve of the tiny model (its readiness while loading), then dbfly-eval policy=remote
    against it and dbfly-eval policy=vlm locally: identical records."""
    import urllib.request

    cache = tiny_cache[0]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    common = [f"paths.cache_dir={cache}", "model.pretrain.enabled=false", "threads=1"]
    proc, url, log = start_serve([*common, f"hydra.run.dir={tmp_path / 'serve'}"], tmp_path, env)
    try:
        seen = set()
        deadline = time.time() + 120
        while time.time() < deadline and "ready" not in seen:
            assert proc.poll() is None, log.read_text()[-3000:]
            seen.add(json.loads(urllib.request.urlopen(url.replace("ws", "http") + "/healthz").read())["status"])
            time.sleep(0.05)
        assert seen == {"loading", "ready"}  # /healthz answered while the model loaded
        ev = [sys.executable, "-m", "dbfly.cli.eval", "tracking=none", f"data.root={tiny_bench}", "data.split=test",
              "eval.max_steps=3", "eval.batch_size=6", "eval.progress=false", "eval.rerun=none", *common]
        remote = subprocess.run(ev + ["policy=remote", f"policy.url={url}", f"hydra.run.dir={tmp_path / 'remote'}"],
                                cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert remote.returncode == 0, remote.stderr[-3000:]
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    assert proc.returncode == 0 and (tmp_path / "serve" / "serve_stats.json").is_file()
    local = subprocess.run(ev + ["policy=vlm", f"hydra.run.dir={tmp_path / 'local'}"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
    assert local.returncode == 0, local.stderr[-3000:]
    a, b = [(tmp_path / d / "records" / "test.jsonl").read_text() for d in ("local", "remote")]
    assert a == b and len(a.splitlines()) == 6


def test_serve_bench_rounds_alternate_modes(tiny):
    from dbfly.bench.serve_bench import _throughput

    # the batch closes as soon as it holds both clients' steps, so a long wait costs nothing when they arrive
    # together; 2 s was too short on a loaded 2-core machine (the second request came later, a batch of one)
    batched, single = _throughput(_vlm(tiny, max_new_tokens=8), clients=2, rounds=1, max_wait_ms=60_000)
    assert batched["decisions"] == single["decisions"] == 2
    assert batched["mean_batch_steps"] == 2 and single["mean_batch_steps"] == 1


@pytest.mark.slow
def test_serve_bench_runs_small(tiny_cache):
    from dbfly.bench.serve_bench import bench_serve

    r = bench_serve(tiny_cache[0], clients=2, requests_per_client=1, max_new_tokens=8, overhead_requests=1)
    assert r["batched"]["decisions"] == r["one_at_a_time"]["decisions"] == 2 and r["one_at_a_time"]["mean_batch_steps"] == 1
    assert set(r["overhead"]) == {"128px_raw", "128px_png", "448px_png", "1024px_raw", "1024px_png", "1024px_jpeg"}
    assert all(v["overhead_ms_p50"] > 0 for v in r["overhead"].values())


@pytest.mark.slow
def test_cli_eval_policy_openai_against_the_test_server(tiny_cache, tiny_bench, tmp_path):
    """dbfly-eval policy=openai (conf/policy/openai.yaml) against the OpenAI-compatible test server
    (python -m dbfly.serve.openai_test_server) answering with the tiny model."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    log = tmp_path / "oa.log"
    srv = subprocess.Popen([sys.executable, "-m", "dbfly.serve.openai_test_server", "--model-dir", str(tiny_cache[1]),
                            "--image-size", str(SIZE), "--port", "0"], stdout=open(log, "w"), stderr=subprocess.STDOUT,
                           cwd=tmp_path, env=env)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and srv.poll() is None and "test server at" not in log.read_text():
            time.sleep(0.1)
        assert "test server at" in log.read_text(), log.read_text()[-3000:]
        url = log.read_text().split("test server at ")[1].split()[0]
        r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "tracking=none", "policy=openai", f"policy.base_url={url}",
                            "policy.model=tiny", f"data.root={tiny_bench}", "data.split=test", "eval.max_steps=2",
                            "eval.progress=false", "eval.rerun=none", f"hydra.run.dir={tmp_path / 'run'}"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    finally:
        srv.terminate()
        srv.wait(30)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    recs = [json.loads(x) for x in (tmp_path / "run" / "records" / "test.jsonl").read_text().splitlines()]
    assert len(recs) == 6 and all(d["parse_ok"] for rec in recs for d in rec["decisions"])  # guided: always parses
    assert json.loads((tmp_path / "run" / "policy_stats.json").read_text())["decisions"] == sum(r["steps"] for r in recs)

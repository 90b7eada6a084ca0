"""dbfly-serve as a console script (a baseline policy: no model to load; fast)."""
import json
import os
import signal
import subprocess
import sys
import urllib.request

import pytest
from serve_helpers import item, start_serve

from dbfly.policy.remote import PolicyClient

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def test_serve_a_baseline_answer_and_stop_cleanly(tmp_path):
    proc, url, log = start_serve(["policy=fixed", f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, ENV)
    try:
        health = json.loads(urllib.request.urlopen(url.replace("ws://", "http://") + "/healthz", timeout=5).read())
        c = PolicyClient(url)
        meta = c.connect_waiting(30)
        assert meta["policy"] == "fixed" and meta["variant"] is None
        assert c.act([item()])[0]["waypoints_body"][0] == [1.0, 0.0, 0.0]
        c.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    assert health["status"] in ("loading", "ready")
    assert proc.returncode == 0, log.read_text()
    assert json.loads((tmp_path / "run" / "serve_stats.json").read_text())["results"] == 1
    assert json.loads((tmp_path / "run" / "serve.json").read_text())["handshake"]["protocol"] == 1


def test_refuses_another_address_without_a_key(tmp_path):
    env = {k: v for k, v in ENV.items() if k != "DBFLY_SERVE_API_KEY"}
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.serve", "policy=fixed", "serve.port=0", "serve.host=0.0.0.0",
                        f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0 and "reachable from other machines: set an API key" in r.stdout + r.stderr


def test_refuses_a_key_on_the_command_line_and_unservable_policies():
    from omegaconf import OmegaConf

    from dbfly.cli.serve import build_served, settings_from

    with pytest.raises(SystemExit, match="never given on the command line"):
        settings_from(OmegaConf.create({"serve": {"api_key": "a" * 20, "api_key_env": "X", "api_key_file": None}}))
    for name in ("expert", "remote", "openai"):
        with pytest.raises(SystemExit, match="cannot be served"):
            build_served(OmegaConf.create({"policy": {"name": name}}))


def test_eval_policy_remote_against_dbfly_serve(tiny_bench, tmp_path):
    """dbfly-eval policy=remote through conf/policy/remote.yaml against dbfly-serve policy=fixed: the
    records of the fixed policy flown locally; the client's counters in policy_stats.json."""
    from dbfly.evaluation.rollout import EvalSettings
    from dbfly.evaluation.runner import evaluate
    from dbfly.policy.baselines import FixedPolicy
    from dbfly.sim.procedural import ProceduralSimulator

    proc, url, log = start_serve(["policy=fixed", f"hydra.run.dir={tmp_path / 'serve'}"], tmp_path, ENV)
    try:
        r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "tracking=none", "policy=remote", f"policy.url={url}",
                            f"data.root={tiny_bench}", "data.split=test", "eval.max_steps=3", "eval.batch_size=4",
                            "eval.progress=false", "eval.rerun=none", f"hydra.run.dir={tmp_path / 'remote'}"],
                           cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "policy counters:" in r.stdout
    stats = json.loads((tmp_path / "remote" / "policy_stats.json").read_text())
    assert stats["requests"] >= 3 and stats["connects"] == 1 and "timeouts" not in stats
    evaluate(FixedPolicy(), lambda: ProceduralSimulator(image_size=128), tiny_bench, ["test"], tmp_path / "local",
             EvalSettings(batch_size=4, max_steps=3, rerun="none"), progress=False, n_boot=50)
    a, b = [(tmp_path / d / "records" / "test.jsonl").read_text() for d in ("local", "remote")]
    assert a == b

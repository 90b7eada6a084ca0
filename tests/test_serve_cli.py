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


@pytest.mark.parametrize("args, words", [
    (["serve.host=0.0.0.0"], "reachable from other machines: set an API key"),
    (["+serve.api_key=abcdefghijklmnopqrstuvwxyz"], "never given on the command line"),
    (["policy=expert"], "cannot be served"),
])
def test_refusals(tmp_path, args, words):
    env = {k: v for k, v in ENV.items() if k != "DBFLY_SERVE_API_KEY"}
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.serve", "policy=fixed", "serve.port=0", *args,
                        f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0 and words in r.stdout + r.stderr, r.stdout + r.stderr

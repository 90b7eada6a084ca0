"""Simulator faults against the fake AirSim and scene servers: each recovered (reconnect or scene
reopen, then the episode re-run from its start) or recorded as sim_error with the run going on;
a killed run resumes; dbfly-eval sim=airsim end to end."""
import json
from collections import Counter
import subprocess
import sys

import numpy as np
import pytest
from airsim_helpers import fake_process, write_dataset

from dbfly.data.uav_vln_fov import load_episodes
from dbfly.evaluation.records import RecordWriter
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine, shard
from dbfly.evaluation.runner import evaluate
from dbfly.policy.baselines import ExpertPolicy
from dbfly.sim.airsim import AirSimFactory, AirSimSettings

FAST = dict(rpc_timeout_s=1, reconnect_wait_s=0.05, scene_open_timeout_s=10)


def direct(port, **kw):
    s = AirSimSettings(endpoints=[f"127.0.0.1:{port}"], **{**FAST, **kw})
    s.validate()
    return s


def via_server(port, **kw):
    s = AirSimSettings(endpoints=[], scene_servers=[f"127.0.0.1:{port}"], **{**FAST, **kw})
    s.validate()
    return s


class CountingExpert(ExpertPolicy):
    """The expert, counting which episodes it was told to (re)start."""

    def __init__(self):
        super().__init__()
        self.resets = []

    def reset(self, episodes):
        self.resets += [e.id for e in episodes]
        super().reset(episodes)


def run(episodes, factory, tmp_path, policy=None, retries=2):
    policy = policy or CountingExpert()
    engine = RolloutEngine(policy, factory, EvalSettings(batch_size=1, rerun="none", sim_retries=retries))
    with RecordWriter(tmp_path / "records.jsonl") as w:
        recs = engine.run(shard(episodes, 1, 0), w)
    return [recs[i] for i in np.argsort([r["index"] for r in recs])], policy


@pytest.fixture
def episodes(tmp_path):
    write_dataset(tmp_path / "data")
    return load_episodes(tmp_path / "data", "test")


def starts(ctl):
    return len(ctl.calls("simSetVehiclePose"))


def assert_clean_success(r):
    assert r["success"] and r["steps"] == 6
    np.testing.assert_allclose(r["positions"], [[5.0 * k, 0, -10] for k in range(7)], atol=1e-6)


@pytest.mark.parametrize("fault,method,kind", [
    ({"fault": "delay", "seconds": 3}, "simGetImages", "rpc_timeout"),  # past the 1 s timeout
    ({"fault": "drop"}, "moveOnPath", "rpc_timeout"),  # a dropped connection is never answered
    ({"fault": "malformed"}, "getMultirotorState", "malformed"),
    ({"fault": "malformed"}, "simGetImages", "malformed"),  # half the image bytes
])
def test_fault_recovered_by_reconnect_and_restart(episodes, tmp_path, fault, method, kind):
    with fake_process() as (_, port, ctl):
        ctl("fake_inject", {**fault, "method": method, "after": 2})  # mid-episode, in the third such call
        (r, r2), policy = run(episodes, AirSimFactory(direct(port), 1), tmp_path)
        n_starts = starts(ctl)
    assert r["sim_restarts"] == 1 and r["sim_faults"] == {kind: 1} and r["end_reason"] == "stop"
    assert r["sim_events"] == {"reconnect": 1}
    assert_clean_success(r)  # the re-run's poses only: nothing of the interrupted attempt is kept
    assert r2["sim_restarts"] == 0 and r2["success"]
    assert n_starts == 3  # episode 1 twice, episode 2 once
    assert policy.resets == [r["id"], r["id"], r2["id"]]  # the policy forgot the interrupted attempt


def test_persistent_fault_is_sim_error_and_the_run_continues(episodes, tmp_path):
    with fake_process() as (_, port, ctl):
        ctl("fake_inject", {"fault": "malformed", "method": "simGetImages", "count": 3})  # every attempt of ep 1
        (r, r2), _ = run(episodes, AirSimFactory(direct(port), 1), tmp_path, retries=2)
    assert r["end_reason"] == "sim_error" and not r["success"]
    assert r["sim_restarts"] == 2 and r["sim_faults"] == {"malformed": 3}
    assert "4 bytes" not in r["error"] and "bytes for a 32x32x3 image" in r["error"]
    assert r2["end_reason"] == "stop" and r2["success"] and r2["sim_faults"] == {}


def test_crash_without_scene_server_is_sim_error_for_each_episode(episodes, tmp_path):
    with fake_process() as (_, port, ctl):
        ctl("fake_inject", {"fault": "crash", "method": "moveOnPath", "after": 1})
        (r, r2), _ = run(episodes, AirSimFactory(direct(port), 1), tmp_path, retries=1)
    # the process is gone: reconnects fail and nothing can reopen it
    assert r["end_reason"] == r2["end_reason"] == "sim_error"
    assert r["sim_faults"] == {"connection": 1, "scene_down": 1} and r["sim_restarts"] == 1
    assert "no scene server is configured" in r["error"]
    assert r2["sim_faults"] == {"scene_down": 2}


def test_crashed_scene_reopened_through_the_scene_server(episodes, tmp_path):
    with fake_process(role="scenes") as (_, port, ctl):
        factory = AirSimFactory(via_server(port), 1)
        # the first instance the server opens dies in its 4th flight; later ones are healthy
        ctl("fake_set_launch_faults", [{"fault": "crash", "method": "moveOnPath", "after": 3}], 1)
        (r, r2), _ = run(episodes, factory, tmp_path)
        history = ctl("fake_history")
        factory.close()
        closed = ctl.calls("close_scenes")
    assert history == [[["CityA", 0]], [["CityA", 0]]]  # opened for episode 1, reopened after the crash
    assert r["sim_faults"] == {"connection": 1} and r["sim_restarts"] == 1
    assert r["sim_events"] == {"scene_open": 1, "reconnect": 1, "scene_reopen": 1}
    assert_clean_success(r)
    assert r2["success"] and r2["sim_events"] == {} and r2["sim_faults"] == {}
    assert closed == [["close_scenes", ["127.0.0.1"]]]  # the run's end closes the scenes it opened


def test_scene_switches_and_shared_server_preemption(tmp_path):
    write_dataset(tmp_path / "data", scenes=("CityA", "CityB"), per_scene=2)
    eps = load_episodes(tmp_path / "data", "test")
    assert [e.scene for e in eps] == ["CityA", "CityA", "CityB", "CityB"]
    with fake_process(role="scenes") as (_, port, ctl):
        factory = AirSimFactory(via_server(port), 2)  # two instances on one released-style server
        engine = RolloutEngine(CountingExpert(), factory, EvalSettings(batch_size=2, rerun="none"))
        with RecordWriter(tmp_path / "r.jsonl") as w:
            recs = {r["id"]: r for r in engine.run(shard(eps, 1, 0), w)}
        history = ctl("fake_history")
        factory.close()
    # A,A for the first pair; B0 takes instance 0 (its server reopens both: B,A), B1 instance 1 (B,B)
    assert history == [[["CityA", 0], ["CityA", 0]], [["CityB", 0], ["CityA", 0]], [["CityB", 0], ["CityB", 0]]]
    b0, b1 = recs[eps[2].id], recs[eps[3].id]
    # B1's reopen restarted B0 on the fresh instance without using up a retry
    assert b0["sim_preemptions"] == 1 and b0["sim_restarts"] == 0 and b0["sim_faults"] == {"scene_reopened": 1}
    assert b1["sim_preemptions"] == 0 and b1["sim_faults"] == {}
    assert all(r["success"] and r["steps"] == 6 for r in recs.values())


class KilledAt(CountingExpert):
    """Stands for a killed process: interrupts the run at the second episode's first decision."""

    def act(self, batch):
        if len(self.resets) > 1:
            raise KeyboardInterrupt
        return super().act(batch)


def test_killed_run_resumes_where_it_stopped(episodes, tmp_path):
    data = tmp_path / "data"
    with fake_process() as (_, port, ctl):
        cfg = EvalSettings(batch_size=1, rerun="none")
        with pytest.raises(KeyboardInterrupt):
            evaluate(KilledAt(), AirSimFactory(direct(port), 1), data, ["test"], tmp_path / "run", cfg,
                     progress=False, n_boot=10)
        done = [json.loads(x)["id"] for x in (tmp_path / "run" / "records" / "test.jsonl").read_text().splitlines()]
        assert done == [episodes[0].id]
        before = starts(ctl)
        policy = CountingExpert()
        m = evaluate(policy, AirSimFactory(direct(port), 1), data, ["test"], tmp_path / "run", cfg, progress=False,
                     n_boot=10)
        assert starts(ctl) - before == 1  # only the unfinished episode flies again
    assert policy.resets == [episodes[1].id]
    assert m["test"]["N"] == 2 and m["test"]["SR"] == 100.0


def test_cli_eval_sim_airsim_on_uav_vln_fov(tmp_path):
    write_dataset(tmp_path / "data")
    with fake_process() as (_, port, ctl):
        ctl("fake_inject", {"fault": "malformed", "method": "getMultirotorState", "after": 3})
        r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "tracking=none", "data=uav_vln_fov", f"data.root={tmp_path / 'data'}",
                            "data.split=test", "sim=airsim", f"sim.endpoints=[127.0.0.1:{port}]", "sim.rpc_timeout_s=1",
                            "policy=expert", "eval.progress=false", "eval.rerun=none", "eval.n_boot=10",
                            f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())["test"]
    assert m["N"] == 2 and m["SR"] == 100.0 and m["NE"] == pytest.approx(2.0, abs=1e-6)
    assert m["sim_restarts"] == 1 and m["sim_faults"] == {"malformed": 1} and m["sim_events"] == {"reconnect": 1}
    recs = [json.loads(x) for x in (tmp_path / "run" / "records" / "test.jsonl").read_text().splitlines()]
    assert [x["sim_restarts"] for x in recs] == [1, 0]
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["sim"]["protocol"] == "dbfly" and cfg["sim"]["front_camera"] == "FrontCameraRecord"


class FlakySim:
    """The procedural simulator with a recoverable fault in one episode's first attempt (3rd flight)."""

    attempts: Counter = None

    def __init__(self, victim):
        from dbfly.sim.procedural import ProceduralSimulator

        self.inner, self.victim, self.flights = ProceduralSimulator(image_size=32), victim, 0

    def reset(self, ep):
        FlakySim.attempts[ep.id] += 1
        self.ep, self.flights = ep, 0
        return self.inner.reset(ep)

    def fly(self, wps):
        self.flights += 1
        if self.ep.id == self.victim and FlakySim.attempts[self.ep.id] == 1 and self.flights == 3:
            from dbfly.sim.base import SimulatorFault

            raise SimulatorFault("injected", "rpc_timeout")
        return self.inner.fly(wps)

    def close(self):
        self.inner.close()


def test_restart_keeps_batch_size_determinism(tiny_bench, tmp_path):
    from dbfly.policy.baselines import RandomPolicy

    eps = load_episodes(tiny_bench, "test")
    out = {}
    for bs in (1, 4):
        FlakySim.attempts = Counter()
        engine = RolloutEngine(RandomPolicy(seed=5), lambda: FlakySim(eps[1].id),
                               EvalSettings(batch_size=bs, rerun="none"))
        with RecordWriter(tmp_path / f"b{bs}.jsonl") as w:
            out[bs] = {r["id"]: r for r in engine.run(shard(eps, 1, 0), w)}
        assert FlakySim.attempts[eps[1].id] == 2 and out[bs][eps[1].id]["sim_restarts"] == 1
    for i, r in out[1].items():
        r4 = out[4][i]
        assert r["end_reason"] == r4["end_reason"] and r["steps"] == r4["steps"]
        np.testing.assert_array_equal(r["positions"], r4["positions"])


def test_cli_eval_vlm_checkpoint_with_release_deliberation_on_airsim(tmp_path):
    """The issue's real-data command, with a tiny merged-style checkpoint for the released one:
    data=uav_vln_fov sim=airsim policy=vlm model.path=<dir> deliberation=release. The cameras
    deliver 96x96 views; the policy resizes them to the model's 64x64 input."""
    from dbfly.model.tiny import ensure_tiny_model

    model_dir = ensure_tiny_model(tmp_path / "cache", seed=0, image_size=64)
    write_dataset(tmp_path / "data")
    with fake_process(image_size=(96, 96)) as (_, port, ctl):
        r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "tracking=none", "data=uav_vln_fov", f"data.root={tmp_path / 'data'}",
                            "data.split=test", "sim=airsim", f"sim.endpoints=[127.0.0.1:{port}]", "sim.image_size=[96,96]",
                            "policy=vlm", f"model.path={model_dir}", "deliberation=release", "policy.decoding=constrained",
                            "eval.max_steps=2", "eval.progress=false", "eval.rerun=none", "eval.n_boot=10",
                            f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
        images = ctl.calls("simGetImages")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    recs = [json.loads(x) for x in (tmp_path / "run" / "records" / "test.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and all(1 <= x["steps"] <= 2 and x["error"] is None for x in recs)
    # constrained decoding: every answer of the random-weight model parses
    assert sum(x["parse_failures"] for x in recs) == 0
    # one front+down request at reset and after each flight of each episode
    assert len(images) == sum(x["steps"] + 1 for x in recs)
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["deliberation"]["preset"] == "release" and cfg["policy"]["name"] == "vlm"

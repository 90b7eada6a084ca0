"""The batched closed-loop engine: protocol, determinism, resume, faults, sharding."""
import json
from collections import Counter

import numpy as np
import pytest

from dbfly.data import load_episodes
from dbfly.evaluation.metrics import load_records
from dbfly.evaluation.records import RecordWriter, records_path
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine, shard
from dbfly.evaluation.runner import evaluate, metrics_from_run
from dbfly.geometry import path_length
from dbfly.policy.baselines import ExpertPolicy, FixedPolicy, RandomPolicy
from dbfly.decision import Decision
from dbfly.sim.procedural import ProceduralSimulator


def run(policy, episodes, tmp_path, name="r", **kw):
    s = EvalSettings(**kw)
    eng = RolloutEngine(policy, lambda: ProceduralSimulator(image_size=32), s)
    with RecordWriter(tmp_path / f"{name}.jsonl") as w:
        recs = eng.run(shard(episodes, s.num_shards, s.shard_index), w)
    return {r["id"]: r for r in recs}, eng


@pytest.fixture(scope="module")
def test_eps(tiny_bench):
    return load_episodes(tiny_bench, "test")


def test_expert_reaches_every_split(tiny_bench, tmp_path):
    for split in ("test", "unobject", "unscene"):
        recs, _ = run(ExpertPolicy(), load_episodes(tiny_bench, split), tmp_path, split)
        sr = np.mean([r["success"] for r in recs.values()])
        assert sr >= 0.95, (split, [(r["id"], r["end_reason"], r["final_distance"]) for r in recs.values()])
        assert all(r["end_reason"] == "stop" for r in recs.values())


def test_record_fields_follow_the_protocol(test_eps, tmp_path):
    recs, _ = run(ExpertPolicy(), test_eps, tmp_path)
    for ep in test_eps:
        r = recs[ep.id]
        pos = np.asarray(r["positions"])
        assert len(pos) == r["steps"] + 1  # one logged pose per step plus the start
        np.testing.assert_allclose(pos[0], ep.positions[0], atol=1e-6)
        assert r["path_length"] == pytest.approx(path_length(pos), rel=1e-6)
        assert r["expert_path_length"] == pytest.approx(path_length(ep.positions))
        d = np.linalg.norm(pos - ep.target_position, axis=1)
        assert r["final_distance"] == pytest.approx(d[-1], abs=1e-6)
        assert r["oracle_success"] == bool(d.min() <= 10.0)
        assert r["success"] == (r["end_reason"] == "stop" and d[-1] <= 10.0 and not r["collision"])
        assert [x["t"] for x in r["decisions"]] == list(range(r["steps"]))


def test_batch_size_does_not_change_records(test_eps, tmp_path):
    a, _ = run(RandomPolicy(seed=5), test_eps, tmp_path, "a", batch_size=1)
    b, _ = run(RandomPolicy(seed=5), test_eps, tmp_path, "b", batch_size=16)
    assert a.keys() == b.keys()
    for k in a:
        assert json.dumps(a[k], default=str) == json.dumps(b[k], default=str)


def test_rerun_is_identical(test_eps, tmp_path):
    a, _ = run(RandomPolicy(seed=1), test_eps, tmp_path, "a", batch_size=4)
    b, _ = run(RandomPolicy(seed=1), test_eps, tmp_path, "b", batch_size=4)
    assert json.dumps(a, default=str, sort_keys=True) == json.dumps(b, default=str, sort_keys=True)
    c, _ = run(RandomPolicy(seed=2), test_eps, tmp_path, "c", batch_size=4)
    assert json.dumps(a, default=str, sort_keys=True) != json.dumps(c, default=str, sort_keys=True)


class Killed(BaseException):
    """Not an Exception: the engine must not swallow it (a killed process)."""


class KillAfter:
    name = "kill"

    def __init__(self, policy, calls):
        self.policy, self.calls = policy, calls

    def reset(self, eps):
        self.policy.reset(eps)

    def act(self, batch):
        self.calls -= 1
        if self.calls < 0:
            raise Killed()
        return self.policy.act(batch)


def test_killed_run_resumes_without_loss_or_duplicates(tiny_bench, tmp_path):
    settings = EvalSettings(batch_size=2, rerun="none")
    sim = lambda: ProceduralSimulator(image_size=32)  # noqa: E731
    full = evaluate(ExpertPolicy(), sim, tiny_bench, ["test"], tmp_path / "full", settings, progress=False, n_boot=200)
    with pytest.raises(Killed):
        evaluate(KillAfter(ExpertPolicy(), 25), sim, tiny_bench, ["test"], tmp_path / "cut", settings, progress=False)
    path = records_path(tmp_path / "cut", "test")
    n_before = len(path.read_text().splitlines())
    assert 0 < n_before < 6
    with open(path, "a") as f:  # the kill also left half a line
        f.write('{"id": "half-writ')
    resumed = evaluate(ExpertPolicy(), sim, tiny_bench, ["test"], tmp_path / "cut", settings, progress=False, n_boot=200)
    ids = [json.loads(line)["id"] for line in path.read_text().splitlines()]
    assert len(ids) == len(set(ids)) == 6
    assert resumed["test"]["records_tail_repaired"] == 1
    for key in ("SR", "OSR", "NE", "SPL", "N"):
        assert resumed["test"][key] == pytest.approx(full["test"][key])


class Faulty:
    name = "faulty"

    def __init__(self, kind):
        self.kind = kind

    def reset(self, eps):
        pass

    def act(self, batch):
        if self.kind == "raise":
            raise RuntimeError("boom")
        if self.kind == "count":
            return [Decision(waypoints_body=np.zeros((5, 3)))] * (len(batch) + 1)
        w = {"nan": np.full((5, 3), np.nan), "short": np.ones((3, 3)), "absurd": np.full((5, 3), 1e6)}[self.kind]
        return [Decision(waypoints_body=w) for _ in batch]


@pytest.mark.parametrize("kind, fault", [("raise", "exception:RuntimeError"), ("count", "exception:ValueError"),
                                         ("nan", "non_finite"), ("short", "wrong_waypoints"), ("absurd", "absurd")])
def test_policy_faults_fall_back_and_are_counted(test_eps, tmp_path, kind, fault):
    recs, _ = run(Faulty(kind), test_eps[:3], tmp_path, batch_size=3)
    for r in recs.values():
        # zero waypoints: the UAV hovers, the distance never decreases -> no progress (released rule:
        # 10 distances, the start's included, after 9 flights)
        assert r["end_reason"] == "no_progress" and r["steps"] == 9
        assert r["policy_faults"] == {fault: 9}
        assert all(np.allclose(d["waypoints_body"], 0) for d in r["decisions"])


class BrokenSim(ProceduralSimulator):
    def fly(self, waypoints_world):
        if "-00001-" in self._episode_id:
            raise ConnectionError("scene crashed")
        return super().fly(waypoints_world)

    def reset(self, episode):
        self._episode_id = episode.id
        return super().reset(episode)


def test_simulator_fault_marks_one_episode_and_run_continues(test_eps, tmp_path):
    eng = RolloutEngine(ExpertPolicy(), lambda: BrokenSim(image_size=32), EvalSettings(batch_size=4))
    with RecordWriter(tmp_path / "x.jsonl") as w:
        recs = {r["id"]: r for r in eng.run(list(enumerate(test_eps)), w)}
    broken = [r for r in recs.values() if "00001" in r["id"]]
    assert len(broken) == 1 and broken[0]["end_reason"] == "sim_error" and "scene crashed" in broken[0]["error"]
    assert all(r["end_reason"] == "stop" for r in recs.values() if r not in broken)
    assert len(recs) == len(test_eps)


class Scripted:
    name = "scripted"

    def __init__(self, w, stop):
        self.w, self.stop = np.asarray(w, float), stop

    def reset(self, eps):
        pass

    def act(self, batch):
        return [Decision(waypoints_body=self.w, stop=self.stop) for _ in batch]


def test_end_reasons(test_eps, tmp_path):
    ep = [e for e in test_eps if -e.positions[0][2] > 8][:1]
    down = [[0, 0, 10.0 * k] for k in range(1, 6)]  # 50 m straight down: into the ground
    r = next(iter(run(Scripted(down, False), ep, tmp_path, "c")[0].values()))
    assert r["end_reason"] == "collision" and r["collision"] and not r["success"] and r["steps"] == 1
    r = next(iter(run(Scripted(np.zeros((5, 3)), True), ep, tmp_path, "s")[0].values()))
    assert r["end_reason"] == "stop" and r["steps"] == 1 and r["success"] == (r["final_distance"] <= 10)
    up = [[0, 0, -0.2 * k] for k in range(1, 6)]  # climbing away: no progress after 9 flights (10 distances)
    r = next(iter(run(Scripted(up, False), ep, tmp_path, "u")[0].values()))
    assert r["end_reason"] == "no_progress" and r["steps"] == 9
    circle = [[0.0, 0.0, 0.0]] * 5
    r = next(iter(run(Scripted(circle, False), ep, tmp_path, "l", max_steps=3, no_progress_steps=50)[0].values()))
    assert r["end_reason"] == "step_limit" and r["steps"] == 3


def test_shards_partition_and_merge(tiny_bench, tmp_path):
    eps = load_episodes(tiny_bench, "test")
    parts = [shard(eps, 3, k) for k in range(3)]
    ids = [e.id for p in parts for _, e in p]
    assert sorted(ids) == sorted(e.id for e in eps) and len(ids) == len(set(ids))
    sim = lambda: ProceduralSimulator(image_size=32)  # noqa: E731
    for k in range(3):
        evaluate(RandomPolicy(seed=0), sim, tiny_bench, ["test"], tmp_path / "sharded",
                 EvalSettings(num_shards=3, shard_index=k), progress=False, n_boot=100)
    whole = evaluate(RandomPolicy(seed=0), sim, tiny_bench, ["test"], tmp_path / "whole", EvalSettings(),
                     progress=False, n_boot=100)
    merged = metrics_from_run(tmp_path / "sharded", n_boot=100)
    assert len(load_records(tmp_path / "sharded")["test"]) == len(eps)
    for key in ("SR", "OSR", "NE", "SPL", "N", "end_reasons"):
        assert merged["test"][key] == whole["test"][key]


def test_fixed_and_random_are_weak(test_eps, tmp_path):
    fixed, _ = run(FixedPolicy(), test_eps, tmp_path, "f")
    assert not any(r["success"] for r in fixed.values())
    assert Counter(r["end_reason"] for r in fixed.values()).keys() <= {"no_progress", "collision", "step_limit"}


@pytest.mark.slow
def test_expert_upper_bound_on_small_benchmark(tmp_path):
    """The protocol check of issue 3 at the demo scale: expert SR >= 95% on every split."""
    import yaml
    from pathlib import Path

    from dbfly.sim.benchmark import generate_benchmark

    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf" / "benchmark" / "small.yaml").read_text())
    cfg["splits"] = {k: v for k, v in cfg["splits"].items() if k != "train"}
    generate_benchmark(cfg, tmp_path / "small")
    m = evaluate(ExpertPolicy(), lambda: ProceduralSimulator(), tmp_path / "small", ["test", "unobject", "unscene"],
                 tmp_path / "run", EvalSettings(), progress=False, n_boot=200)
    for split in ("test", "unobject", "unscene"):
        assert m[split]["SR"] >= 95.0, (split, m[split]["end_reasons"])

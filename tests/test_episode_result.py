"""EpisodeResult: the typed record the engine builds, the writer writes, and metrics, MLflow and
reports read back, field for field as the JSON line."""
import json
from dataclasses import fields

import numpy as np

from dbfly.data.uav_vln_fov import load_episodes
from dbfly.evaluation.metrics import load_records, metrics_by_split
from dbfly.evaluation.records import EpisodeResult, RecordWriter
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine, shard
from dbfly.policy.baselines import RandomPolicy
from dbfly.sim.procedural import ProceduralSimulator


def test_the_engine_writes_typed_results_that_read_back_equal(tiny_bench, tmp_path):
    eps = load_episodes(tiny_bench, "test")[:3]
    s = EvalSettings(batch_size=2, max_steps=6)
    engine = RolloutEngine(RandomPolicy(seed=0), lambda: ProceduralSimulator(image_size=32), s)
    with RecordWriter(tmp_path / "records" / "test.jsonl") as w:
        results = engine.run(shard(eps, 1, 0), w)
    assert all(isinstance(r, EpisodeResult) for r in results)
    lines = [json.loads(x) for x in (tmp_path / "records" / "test.jsonl").read_text().splitlines()]
    names = [f.name for f in fields(EpisodeResult) if f.name != "extras"]
    assert all(list(line) == names for line in lines)  # the record's keys are the type's fields, in order
    back = {r.id: r for r in load_records(tmp_path)["test"]}
    for r in results:
        b = back[r.id]
        assert isinstance(b, EpisodeResult) and b == r and b["success"] is b.success
        assert np.allclose(b.positions, r.positions, atol=1e-6) and b.extras == {}
    m = metrics_by_split(load_records(tmp_path), ci=False)
    assert m["test"]["N"] == 3 and m["test"]["decisions"] == sum(r.steps for r in results)


def test_a_record_line_with_unknown_or_missing_keys_reads():
    r = EpisodeResult.from_record({"id": "a", "split": "test", "success": True, "flown_positions": [[0, 0, 0]]})
    assert r.success and r.scene is None and r.extras == {"flown_positions": [[0, 0, 0]]}
    assert r.get("flown_positions") == [[0, 0, 0]] and list(r.to_record())[-1] == "flown_positions"

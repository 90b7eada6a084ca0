"""dbfly-eval driven as a user would: records, metrics, table and recordings in the run dir."""
import json
import subprocess
import sys

import pytest


def dbfly_eval(*args):
    cmd = list(args[:1]) if args and args[0] in ("metrics", "compare") else []
    rest = list(args[len(cmd):])
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", *cmd, "tracking=none", *rest], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_eval_expert_writes_records_metrics_and_recordings(tiny_bench, tmp_path):
    out = dbfly_eval("policy=expert", f"data.root={tiny_bench}", "eval.rerun=first:1", "eval.progress=false",
                     f"hydra.run.dir={tmp_path}")
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) >= {"test", "unobject", "unscene", "overall"}
    for split in ("test", "unobject", "unscene"):
        lines = (tmp_path / "records" / f"{split}.jsonl").read_text().splitlines()
        recs = [json.loads(x) for x in lines]
        assert metrics[split]["N"] == len(recs)
        assert metrics[split]["SR"] == pytest.approx(100.0 * sum(r["success"] for r in recs) / len(recs))
        assert len(list((tmp_path / "recordings" / split).glob("*.rrd"))) == 1
    # the paper's column order in the printed table
    header = next(line for line in out.splitlines() if line.startswith("Split"))
    assert header.index("SR") < header.index("OSR") < header.index("NE") < header.index("SPL")
    assert "Test UO" in out and "Test US" in out


def test_eval_detector_stop_and_metrics_command(tiny_bench, tmp_path):
    """The expert flies, the oracle detector decides the stop: a detector that raised would be
    turned into fallbacks by the engine (policy_faults), so the run must show none and real stops."""
    import numpy as np

    dbfly_eval("policy=expert", "stop=detector", f"data.root={tiny_bench}", "data.split=test", "eval.rerun=none",
               "eval.progress=false", f"hydra.run.dir={tmp_path}")
    first = json.loads((tmp_path / "metrics.json").read_text())
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["stop"]["max_depth"] == 18.0
    recs = [json.loads(x) for x in (tmp_path / "records" / "test.jsonl").read_text().splitlines()]
    assert all(r["policy_faults"] == {} and r["fallbacks"] == {} for r in recs), [r["policy_faults"] for r in recs]
    stops = [r for r in recs if r["end_reason"] == "stop"]
    assert stops
    # each stop was decided where the target was seen under 18 m of planar depth: in a 90-degree view
    # that is at most 18 * sqrt(3) m of range (image corner), plus 5 m from the object's surface to its centre
    for r in stops:
        decided_at = np.asarray(r["positions"][-2])
        assert np.linalg.norm(decided_at - np.asarray(r["target"])) < 18.0 * 3 ** 0.5 + 5.0, r["id"]
        assert [d["stop"] for d in r["decisions"]] == [False] * (r["steps"] - 1) + [True]
    # and the stops are the detector's, not the expert's own: the expert decides its stop once its plan
    # converges over the target (4-10 m away on this benchmark), the detector as soon as it sees it
    far = [np.linalg.norm(np.asarray(r["positions"][-2]) - np.asarray(r["target"])) for r in stops]
    assert max(far) > 12.0, far
    (tmp_path / "metrics.json").unlink()
    dbfly_eval("metrics", f"hydra.run.dir={tmp_path}")
    again = json.loads((tmp_path / "metrics.json").read_text())
    assert again["test"]["SR"] == first["test"]["SR"] and again["test"]["N"] == first["test"]["N"]


def test_compare_command(tiny_bench, tmp_path):
    for p in ("expert", "fixed"):
        dbfly_eval(f"policy={p}", f"data.root={tiny_bench}", "data.split=test", "eval.rerun=none", "eval.progress=false",
                   f"hydra.run.dir={tmp_path / p}")
    dbfly_eval("compare", f"+a={tmp_path / 'expert'}", f"+b={tmp_path / 'fixed'}", f"hydra.run.dir={tmp_path / 'cmp'}")
    res = json.loads((tmp_path / "cmp" / "comparison.json").read_text())["splits"]["test"]["SR"]
    a = [json.loads(x)["success"] for x in (tmp_path / "expert" / "records" / "test.jsonl").read_text().splitlines()]
    b = [json.loads(x)["success"] for x in (tmp_path / "fixed" / "records" / "test.jsonl").read_text().splitlines()]
    assert res["diff"] == pytest.approx(100.0 * (sum(a) - sum(b)) / len(a))
    assert res["only_a"] == sum(1 for x in a if x) - sum(1 for x, y in zip(a, b) if x and y)

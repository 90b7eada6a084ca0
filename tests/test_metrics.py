"""Metrics from episode records: hand-computed values, SPL edges, bootstrap, paired tests, files."""
import json
import math

import numpy as np
import pytest

from dbfly.evaluation.metrics import (
    END_REASONS, bootstrap_ci, episode_spl, format_table, load_records, metrics_by_split,
    paired_comparison, split_metrics, write_metrics,
)


def rec(id, split="test", success=False, oracle=None, dense=None, final=50.0, expert=40.0, path=30.0,
        steps=10, end=None, pf=0, fb=None):
    oracle = success if oracle is None else oracle
    dense = oracle if dense is None else dense
    end = end or ("stop" if success else "step_limit")
    return {"id": id, "split": split, "success": success, "oracle_success": oracle,
            "oracle_success_dense": dense, "final_distance": final, "expert_path_length": expert,
            "path_length": path, "steps": steps, "end_reason": end, "parse_failures": pf,
            "fallbacks": fb or {}, "positions": [[0, 0, 0]], "target": [1, 2, 3], "decisions": []}


def four():
    # e1 success: L = 50-10 = 40, P = 40        -> SPL 40/40 = 1
    # e2 success: L = 30-10 = 20, P = 40        -> SPL 20/40 = 0.5
    # e3 collision, oracle hit, final 20 m      -> SPL 0
    # e4 step limit, final 600 m (> 500 m cap), only the dense oracle hit -> SPL 0
    return [
        rec("e1", success=True, final=5.0, expert=50.0, path=40.0, steps=10, pf=1, fb={"no_json": 1}),
        rec("e2", success=True, final=8.0, expert=30.0, path=40.0, steps=20),
        rec("e3", oracle=True, final=20.0, expert=60.0, path=30.0, steps=5, end="collision", pf=2,
            fb={"no_json": 2, "clamp": 1}),
        rec("e4", oracle=False, dense=True, final=600.0, expert=40.0, path=100.0, steps=100, end="step_limit"),
    ]


def test_split_metrics_hand_computed():
    m = split_metrics(four())
    assert m["N"] == 4
    assert m["SR"] == pytest.approx(50.0)       # 2/4
    assert m["OSR"] == pytest.approx(75.0)      # e1, e2, e3 / 4
    assert m["NE"] == pytest.approx(11.0)       # (5 + 8 + 20) / 3, e4 over the cap
    assert m["ne_excluded"] == 1 and m["ne_n"] == 3
    assert m["SPL"] == pytest.approx(37.5)      # (1 + 0.5 + 0 + 0) / 4
    assert m["end_reasons"] == {"stop": 2, "collision": 1, "no_progress": 0, "step_limit": 1, "sim_error": 0}
    assert list(m["end_reasons"]) == list(END_REASONS)
    assert m["decisions"] == 135 and m["mean_steps"] == pytest.approx(33.75)
    assert m["parse_failures"] == 3 and m["parse_failure_rate"] == pytest.approx(3 / 135)
    assert m["fallbacks"] == {"clamp": 1, "no_json": 3}
    assert m["mean_path_length"] == pytest.approx(52.5)  # (40 + 40 + 30 + 100) / 4
    assert "SR_ci" not in m


def test_dense_protocol_changes_only_osr():
    a, b = split_metrics(four(), protocol="dbfly"), split_metrics(four(), protocol="dense")
    assert b["OSR"] == pytest.approx(100.0)     # e4 flew within 10 m between logged poses
    for k in ("SR", "NE", "SPL", "end_reasons"):
        assert a[k] == b[k]
    with pytest.raises(ValueError, match="bogus"):
        split_metrics(four(), protocol="bogus")


def test_spl_edges():
    assert episode_spl(True, 50.0, 30.0) == 1.0    # path shorter than L = 40: capped at 1
    assert episode_spl(True, 50.0, 80.0) == 0.5    # 40 / 80
    assert episode_spl(False, 50.0, 40.0) == 0.0   # failure
    assert episode_spl(True, 8.0, 5.0) == 0.0      # expert < 10 m: L = -2, -2/5 clipped at 0
    assert episode_spl(True, 8.0, 0.0) == 0.0      # max(L, P) = 0: defined as 0, no division
    assert episode_spl(True, 10.0, 0.0) == 0.0     # L = 0, P = 0
    assert episode_spl(True, 30.0, 0.0) == 1.0     # L = 20 > P = 0: 20/20
    assert episode_spl(True, 25.0, 15.0, success_radius=5.0) == 1.0
    with pytest.raises(ValueError):
        episode_spl(True, 50.0, -1.0)


def test_ne_cap_and_missing_distance():
    rs = [rec("a", final=100.0), rec("b", final=400.0), rec("c", final=None, end="sim_error")]
    m = split_metrics(rs)
    assert m["NE"] == pytest.approx(250.0) and m["ne_excluded"] == 1 and m["ne_nonfinite"] == 1
    m = split_metrics(rs, ne_cap=200.0)
    assert m["NE"] == pytest.approx(100.0) and m["ne_excluded"] == 2
    assert split_metrics([rec("a", final=900.0)])["NE"] is None


def test_errors():
    with pytest.raises(ValueError, match="no episode"):
        split_metrics([])
    with pytest.raises(ValueError, match="landed"):
        split_metrics([rec("a", end="landed")])
    with pytest.raises(ValueError, match="'e2'"):
        split_metrics(four() + [rec("e2")])
    split_metrics([rec("x", split="test"), rec("x", split="unobject")])  # same id, other split: fine
    bad = rec("a")
    bad["success"] = "false"
    with pytest.raises(ValueError, match="success"):
        split_metrics([bad])


def test_bootstrap_ci_properties():
    rng = np.random.default_rng(1)
    small, large = rng.random(20) < 0.5, rng.random(2000) < 0.5
    lo, hi = bootstrap_ci(small, seed=3)
    assert lo <= small.mean() <= hi and lo < hi
    assert bootstrap_ci(small, seed=3) == (lo, hi)
    cont = rng.random(50)
    assert bootstrap_ci(cont, seed=4) == bootstrap_ci(cont, seed=4) != bootstrap_ci(cont, seed=5)
    lo2, hi2 = bootstrap_ci(large, seed=3)
    assert hi2 - lo2 < (hi - lo) / 3   # width ~ 1/sqrt(N): 10x smaller for 100x N
    assert bootstrap_ci(np.full(7, 0.1)) == (0.1, 0.1)
    assert bootstrap_ci([0.7]) == (0.7, 0.7)
    lo90, hi90 = bootstrap_ci(small, alpha=0.1, seed=3)
    assert lo <= lo90 <= hi90 <= hi
    with pytest.raises(ValueError):
        bootstrap_ci([])


def test_split_metrics_ci():
    rs = [rec(f"e{i}", success=i % 3 == 0, oracle=i % 2 == 0, path=45.0) for i in range(30)]
    m = split_metrics(rs, ci=True, n_boot=500, seed=7)
    for k in ("SR", "OSR", "SPL"):
        lo, hi = m[f"{k}_ci"]
        assert lo <= m[k] <= hi
    s = np.array([r["success"] for r in rs], float)
    assert m["SR_ci"] == pytest.approx([100 * x for x in bootstrap_ci(s, n_boot=500, seed=7)])
    assert split_metrics(rs, ci=True, n_boot=500, seed=7) == m


def test_paired_identical_runs():
    a = four()
    p = paired_comparison(a, four(), metric="SR")
    assert p["diff"] == 0.0 and p["ci"] == [0.0, 0.0] and p["p_value"] == 1.0
    assert p["only_a"] == p["only_b"] == 0 and p["N"] == 4
    assert paired_comparison(a, four(), metric="SPL")["diff"] == 0.0


def test_paired_mcnemar_hand_computed():
    # 6 episodes only a succeeds, 1 only b, 2 both, 1 neither:
    # p = 2 * (C(7,0) + C(7,1)) / 2^7 = 2 * 8 / 128 = 0.125; SR a = 80 %, b = 30 %, diff 50 points
    sa = [1] * 6 + [0] + [1, 1] + [0]
    sb = [0] * 6 + [1] + [1, 1] + [0]
    a = [rec(f"e{i}", success=bool(x)) for i, x in enumerate(sa)]
    b = [rec(f"e{i}", success=bool(x)) for i, x in enumerate(sb)][::-1]  # order does not matter
    p = paired_comparison(a, b, metric="SR", n_boot=1000, seed=0)
    assert (p["only_a"], p["only_b"], p["both"], p["neither"]) == (6, 1, 2, 1)
    assert p["p_value"] == pytest.approx(0.125)
    assert p["a"] == pytest.approx(80.0) and p["b"] == pytest.approx(30.0) and p["diff"] == pytest.approx(50.0)
    lo, hi = p["ci"]
    assert lo <= 50.0 <= hi
    assert paired_comparison(b, a)["diff"] == pytest.approx(-50.0)
    assert paired_comparison(a, b, seed=0, n_boot=1000) == p


def test_paired_errors():
    with pytest.raises(ValueError, match=r"only in a: \[test/e4\]"):
        paired_comparison(four(), four()[:3])
    with pytest.raises(ValueError, match=r"only in b: \[test/x\]"):
        paired_comparison(four(), four() + [rec("x")])
    with pytest.raises(ValueError, match="NE"):
        paired_comparison(four(), four(), metric="NE")


def test_metrics_by_split_overall_pools_eval_splits():
    rs = four() + [rec("u1", split="unobject", success=True, expert=50.0, path=40.0),
                   rec("t1", split="train", success=True)]
    m = metrics_by_split(rs, ci=True, n_boot=200)
    assert list(m) == ["test", "unobject", "train", "overall"]
    assert m["overall"]["N"] == 5 and m["overall"]["splits"] == ["test", "unobject"]
    assert m["overall"]["SR"] == pytest.approx(60.0)   # (2 + 1) / 5, train excluded
    assert m["overall"]["SPL"] == pytest.approx(50.0)  # (1 + 0.5 + 0 + 0 + 1) / 5
    assert m["unobject"]["SR_ci"] == [100.0, 100.0]


def _write(path, records, tail=""):
    path.write_text("".join(json.dumps(r) + "\n" for r in records) + tail)


def test_load_records_shards_truncation_and_roundtrip(tmp_path):
    d = tmp_path / "records"
    d.mkdir()
    rs = four()
    _write(d / "test.shard0of2.jsonl", rs[:2])
    _write(d / "test.shard1of2.jsonl", rs[2:], tail='{"id": "e5", "split": "te')  # killed writer
    _write(d / "unobject.jsonl", [rec("u1", split="unobject", success=True)])
    loaded = load_records(tmp_path)
    assert sorted(loaded) == ["test", "unobject"]
    assert sorted(r["id"] for r in loaded["test"]) == ["e1", "e2", "e3", "e4"]
    assert loaded.truncated_lines == 1 and loaded.truncated_by_split == {"test": 1}
    m = metrics_by_split(loaded, ci=False)
    assert m["test"]["SR"] == pytest.approx(50.0) and m["test"]["truncated_lines"] == 1
    assert m["unobject"]["truncated_lines"] == 0 and m["overall"]["truncated_lines"] == 1
    path = write_metrics(tmp_path, m)
    back = json.loads(path.read_text())
    assert back["test"]["SPL"] == pytest.approx(37.5) and back["test"]["NE"] == pytest.approx(11.0)
    table = format_table(m)
    assert "Test UO" in table and "Test US" in table and "50.00" in table and "37.50" in table
    assert "collision" in table


def test_load_records_rejects_bad_lines(tmp_path):
    d = tmp_path / "records"
    d.mkdir()
    f = d / "test.jsonl"
    f.write_text(json.dumps(rec("a")) + "\n{broken\n" + json.dumps(rec("b")) + "\n")
    with pytest.raises(ValueError, match=r"test\.jsonl:2"):
        load_records(tmp_path)
    f.write_text(json.dumps(rec("a")) + "\n{broken\n")  # newline-terminated: not a truncation
    with pytest.raises(ValueError, match=r"test\.jsonl:2"):
        load_records(tmp_path)
    _write(f, [rec("a")])
    _write(d / "test.shard1of2.jsonl", [rec("a")])  # a resumed run writing an episode twice
    with pytest.raises(ValueError, match="'a'"):
        load_records(tmp_path)
    with pytest.raises(FileNotFoundError):
        load_records(tmp_path / "nowhere")


def test_format_table_intervals_and_missing_split():
    m = metrics_by_split(four(), ci=True, n_boot=200)
    t = format_table(m)
    lines = t.splitlines()
    assert lines[0].split() == ["Split", "N", "SR", "OSR", "NE", "SPL"]
    test_row = next(line for line in lines if line.startswith("Test "))
    assert "[" in test_row and "11.00" in test_row
    assert any(line.startswith("Test US") and " - " in line for line in lines)
    assert not math.isnan(m["test"]["SR_ci"][0])

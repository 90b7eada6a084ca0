"""dbfly-eval compare over seeds: runs paired in order, episodes of every pair pooled."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dbfly.evaluation.compare import compare_runs
from dbfly.evaluation.rollout import EvalSettings
from dbfly.evaluation.runner import evaluate
from dbfly.policy.baselines import ExpertPolicy, RandomPolicy
from dbfly.sim.procedural import ProceduralSimulator


@pytest.fixture(scope="module")
def runs(tiny_bench, tmp_path_factory):
    root = tmp_path_factory.mktemp("pooled")
    sim = lambda: ProceduralSimulator(image_size=32)  # noqa: E731
    out = {}
    for name, make in (("expert", lambda s: ExpertPolicy()), ("random", lambda s: RandomPolicy(seed=s))):
        out[name] = []
        for s in (0, 1):
            d = root / f"{name}{s}"
            evaluate(make(s), sim, tiny_bench, ["test", "unobject"], d, EvalSettings(rerun="none"), progress=False,
                     n_boot=10)
            out[name].append(str(d))
    out["tiny_bench"] = tiny_bench
    return out


def _successes(run_dir, split):
    lines = (Path(run_dir) / "records" / f"{split}.jsonl").read_text().splitlines()
    return {json.loads(x)["id"]: json.loads(x)["success"] for x in lines}


def test_pooled_over_seeds_counts_every_pair(runs):
    res = compare_runs(runs["expert"], runs["random"], n_boot=50)
    for split, n_eps in (("test", 6), ("unobject", 4)):
        a = [_successes(d, split) for d in runs["expert"]]
        b = [_successes(d, split) for d in runs["random"]]
        only_a = sum(a[k][i] and not b[k][i] for k in range(2) for i in a[k])
        only_b = sum(b[k][i] and not a[k][i] for k in range(2) for i in a[k])
        sr = res[split]["SR"]
        assert sr["N"] == 2 * n_eps and (sr["only_a"], sr["only_b"]) == (only_a, only_b)
        assert sr["diff"] == pytest.approx(100.0 * (only_a - only_b) / (2 * n_eps))
    assert res["overall"]["SR"]["N"] == 20
    assert res["overall"]["SR"]["only_a"] == res["test"]["SR"]["only_a"] + res["unobject"]["SR"]["only_a"]


def test_unpaired_lists_are_refused(runs):
    with pytest.raises(ValueError, match="same number of runs"):
        compare_runs(runs["expert"], runs["random"][:1])


def test_cli_compare_takes_lists(runs, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "compare", f"+a=[{','.join(runs['expert'])}]",
                        f"+b=[{','.join(runs['random'])}]", f"hydra.run.dir={tmp_path}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    saved = json.loads((tmp_path / "comparison.json").read_text())
    assert saved["a"] == runs["expert"] and saved["splits"]["overall"]["SR"]["N"] == 20
    assert "overall   N=  20" in r.stdout
    # two seeds: the seed-level lines and their numbers, as seed_level_sr gives them
    from dbfly.evaluation.seed_level import seed_level_sr

    lv = seed_level_sr(runs["expert"], runs["random"])
    assert set(saved["seed_level"]) == set(lv) == {"test", "unobject", "overall"}
    assert saved["seed_level"]["overall"]["diffs"] == pytest.approx(lv["overall"]["diffs"])
    assert "overall   seed level, 2 pairs:" in r.stdout and "smallest possible 0.5" in r.stdout


def test_seed_level_statistics_by_hand():
    from dbfly.evaluation.seed_level import seed_summary, sign_flip_p, t975

    # diffs +6, -2, +2: mean 2, sd 4 (deviations 4, -4, 0), se 4 / sqrt(3), t_{0.975}(2) = 4.3027
    s = seed_summary([6.0, -2.0, 2.0])
    half = 4.3027 * 4.0 / 3 ** 0.5
    assert s["mean"] == pytest.approx(2.0) and s["t_interval"] == pytest.approx([2.0 - half, 2.0 + half], rel=1e-4)
    # sums of +-6 +-2 +-2 at least |6| in absolute value: 10, 6, 6 and their negatives, 6 of the 8
    assert s["sign_flip_p"] == pytest.approx(6 / 8) and s["smallest_possible_p"] == pytest.approx(0.25)
    assert sign_flip_p([3.0, 1.0, 2.0]) == pytest.approx(2 / 8)  # only all + and all - reach |6|
    assert seed_summary([5.0])["t_interval"] is None and seed_summary([5.0])["sign_flip_p"] == 1.0
    assert t975(2) == pytest.approx(4.303, abs=1e-3) and 1.96 < t975(200) < t975(31) < t975(30)
    with pytest.raises(ValueError, match="must be >= 1"):
        t975(0)


def test_seed_level_is_one_sr_difference_per_run_pair(runs):
    from dbfly.evaluation.seed_level import seed_level_sr

    lv = seed_level_sr(runs["expert"], runs["random"])
    for split in ("test", "unobject"):
        diffs = []
        for da, db in zip(runs["expert"], runs["random"]):
            a, b = _successes(da, split), _successes(db, split)
            diffs.append(100.0 * (sum(a.values()) - sum(b.values())) / len(a))
        assert lv[split]["diffs"] == pytest.approx(diffs) and lv[split]["pairs"] == 2
    per_pair = [100.0 * (sum(_successes(da, "test").values()) + sum(_successes(da, "unobject").values())
                         - sum(_successes(db, "test").values()) - sum(_successes(db, "unobject").values())) / 10
                for da, db in zip(runs["expert"], runs["random"])]
    assert lv["overall"]["diffs"] == pytest.approx(per_pair)
    with pytest.raises(ValueError, match="same number of runs"):
        seed_level_sr(runs["expert"], runs["random"][:1])


def test_unpaired_statistics_by_hand():
    from dbfly.evaluation.seed_level import permutation_p, unpaired_summary, welch_df

    # a = 10, 20, 30 (variance 100), b = 10, 14 (variance 8): q_a = 100/3, q_b = 4,
    # df = (q_a + q_b)^2 / (q_a^2 / 2 + q_b^2 / 1) = 1393.78 / 571.56 = 2.4386
    assert welch_df(100.0, 3, 8.0, 2) == pytest.approx(2.4386, abs=1e-4)
    s = unpaired_summary([10, 20, 30], [10, 14])
    half = 4.3027 * (100 / 3 + 4) ** 0.5  # df rounded down to 2
    assert s["diff"] == pytest.approx(8.0) and s["t_interval"] == pytest.approx([8 - half, 8 + half], rel=1e-4)
    # the 10 ways of dealing 10, 20, 30, 10, 14 into 3 + 2: |mean difference| >= 8 for {10,20,30} (twice, one per
    # 10), {10,20,10}, {10,10,14} and {20,30,14}: 5 of 10
    assert permutation_p([10, 20, 30], [10, 14]) == (pytest.approx(0.5), 10)
    assert s["permutation_p"] == pytest.approx(0.5) and s["assignments"] == 10
    assert welch_df(0.0, 3, 0.0, 4) == 5.0  # no spread in either row: the pooled df
    with pytest.raises(ValueError, match="at least 2 runs"):
        unpaired_summary([10.0], [10.0, 12.0])
    with pytest.raises(ValueError, match="at most 20 runs"):
        unpaired_summary([1.0] * 11, [2.0] * 10)


def test_cli_compare_rows_of_different_sizes_is_unpaired(runs, tmp_path):
    """Three runs against two: no pooled or paired test (no pairs), the unpaired seed level from the records."""
    a, b = runs["expert"] + runs["random"][:1], runs["random"]
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "compare", f"+a=[{','.join(a)}]",
                        f"+b=[{','.join(b)}]", f"hydra.run.dir={tmp_path}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    saved = json.loads((tmp_path / "comparison.json").read_text())
    assert "splits" not in saved and "seed_level" not in saved and "no pairs" in r.stdout
    sr = lambda d, split: 100.0 * sum(_successes(d, split).values()) / len(_successes(d, split))  # noqa: E731
    un = saved["seed_level_unpaired"]["test"]
    assert un["sr_a"] == pytest.approx([sr(d, "test") for d in a]) and un["runs_b"] == 2
    assert un["diff"] == pytest.approx(sum(sr(d, "test") for d in a) / 3 - sum(sr(d, "test") for d in b) / 2)
    assert un["assignments"] == 10 and "unpaired, 3 vs 2 runs" in r.stdout
    r1 = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "compare", f"+a=[{a[0]}]", f"+b=[{','.join(b)}]",
                         f"hydra.run.dir={tmp_path / 'one'}"], capture_output=True, text=True)
    assert r1.returncode != 0 and "at least 2 runs a row" in r1.stderr


def test_both_seed_level_views_pool_the_splits_every_run_has(runs, tmp_path):
    """A row whose runs also flew unscene against a row without it: unscene is left out of both views, and
    'overall' pools test and unobject alone for both rows (not unscene for one of them). The wide row's unscene
    episodes are marked failed, so pooling them in would lower its overall SR below the expected one."""
    from dbfly.evaluation.seed_level import seed_level_sr, unpaired_sr

    wide = []
    for s in (0, 1):
        d = tmp_path / f"expert_wide{s}"
        evaluate(ExpertPolicy(), lambda: ProceduralSimulator(image_size=32), runs["tiny_bench"],
                 ["test", "unobject", "unscene"], d, EvalSettings(rerun="none"), progress=False, n_boot=10)
        recs = d / "records" / "unscene.jsonl"
        recs.write_text("".join(json.dumps({**json.loads(x), "success": False}) + "\n"
                                for x in recs.read_text().splitlines()))
        wide.append(str(d))
    pooled_a = [100.0 * (sum(_successes(d, "test").values()) + sum(_successes(d, "unobject").values())) / 10
                for d in wide]
    pooled_b = [100.0 * (sum(_successes(d, "test").values()) + sum(_successes(d, "unobject").values())) / 10
                for d in runs["random"]]
    assert min(pooled_a) > 0  # the expert succeeds on test / unobject, so the failed unscene would show
    un = unpaired_sr(wide, runs["random"])
    lv = seed_level_sr(wide, runs["random"])
    assert set(un) == set(lv) == {"test", "unobject", "overall"}
    assert un["overall"]["sr_a"] == pytest.approx(pooled_a) and un["overall"]["sr_b"] == pytest.approx(pooled_b)
    assert lv["overall"]["diffs"] == pytest.approx([x - y for x, y in zip(pooled_a, pooled_b)])

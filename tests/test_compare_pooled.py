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

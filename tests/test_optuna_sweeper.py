"""The dbfly_optuna Hydra sweeper: trials, resume, FAIL and PRUNED, results file.

The tiny app in tests/optuna_app runs as a subprocess, as a user would run a multirun."""

import math
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

APP = Path(__file__).parent / "optuna_app" / "app.py"


def objective(x, n, mode):
    return -((x - 2.0) ** 2) - (n - 8) ** 2 / 16.0 + (0.5 if mode == "release" else 0.0)


def run_app(tmp_path, *overrides, sweep="sweep", check=True):
    env = {k: v for k, v in os.environ.items() if not k.startswith("DBFLY_OPTUNA_")}
    args = [
        sys.executable, str(APP), "-m", "hydra/sweeper=dbfly_optuna",
        f"hydra.sweeper.storage=sqlite:///{tmp_path / 'optuna.db'}",
        "hydra.sweeper.study_name=test", f"hydra.sweep.dir={tmp_path / sweep}", *overrides,
    ]
    r = subprocess.run(args, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    if check:
        assert r.returncode == 0, r.stdout + r.stderr
    return r


def trials(tmp_path):
    study = optuna.load_study(study_name="test", storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    return study.get_trials()


def results(tmp_path, sweep="sweep"):
    return yaml.safe_load((tmp_path / sweep / "optuna_results.yaml").read_text())


def test_sweep_completes_and_resumes(tmp_path):
    run_app(tmp_path, "hydra.sweeper.n_trials=3")
    ts = trials(tmp_path)
    assert [t.state for t in ts] == [TrialState.COMPLETE] * 3
    for t in ts:
        assert t.value == pytest.approx(objective(**t.params))
        assert t.params["n"] in (4, 8, 12, 16) and t.params["mode"] in ("paper", "release")
        assert -2.0 <= t.params["x"] <= 6.0
        assert Path(t.user_attrs["job_dir"]) == tmp_path / "sweep" / str(t.number)
    res = results(tmp_path)
    best = max(ts, key=lambda t: t.value)
    assert res["best"]["number"] == best.number
    assert res["best"]["value"] == pytest.approx(best.value)
    assert res["best"]["params"] == best.params
    assert [row["number"] for row in res["trials"]] == [0, 1, 2]
    assert res["counts"] == {"COMPLETE": 3}

    # same storage and study name, a larger n_trials: exactly 2 more trials
    run_app(tmp_path, "hydra.sweeper.n_trials=5", sweep="sweep2")
    ts = trials(tmp_path)
    assert len(ts) == 5 and all(t.state == TrialState.COMPLETE for t in ts)
    assert all(t.value == pytest.approx(objective(**t.params)) for t in ts)
    res = results(tmp_path, "sweep2")
    assert res["this_run"] == {"COMPLETE": 2, "PRUNED": 0, "FAIL": 0}
    assert len(res["trials"]) == 5
    assert sorted(p.name for p in (tmp_path / "sweep2").iterdir() if p.is_dir()) == ["3", "4"]
    # the resumed run does not replay the first run's sampler stream
    assert ts[3].params != ts[0].params

    # already done: nothing launched, the summary is still written
    run_app(tmp_path, "hydra.sweeper.n_trials=5", sweep="sweep3")
    assert len(trials(tmp_path)) == 5
    assert results(tmp_path, "sweep3")["this_run"] == {"COMPLETE": 0, "PRUNED": 0, "FAIL": 0}


def test_failed_and_pruned_trials_are_recorded(tmp_path):
    run_app(
        tmp_path, "hydra.sweeper.n_trials=3", "hydra.sweeper.n_jobs=2",
        "hydra.sweeper.pruner.name=median", "hydra.sweeper.pruner.n_startup_trials=1",
        "hydra.sweeper.pruner.n_warmup_steps=0", "hydra.sweeper.metric=val_SR",
        "as_dict=true", "fail_trial=1", "bad_trial=2",
    )
    ts = trials(tmp_path)
    assert [t.state for t in ts] == [TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED]
    assert ts[0].value == pytest.approx(objective(**ts[0].params))
    assert "fails on purpose" in ts[1].user_attrs["error"]
    assert ts[2].intermediate_values == {0: -1e9}  # stopped at the first report
    res = results(tmp_path)
    assert res["counts"] == {"COMPLETE": 1, "FAIL": 1, "PRUNED": 1}
    assert res["this_run"] == {"COMPLETE": 1, "PRUNED": 1, "FAIL": 1}
    assert res["best"]["number"] == 0
    assert [row["state"] for row in res["trials"]] == ["COMPLETE", "FAIL", "PRUNED"]
    assert "fails on purpose" in res["trials"][1]["error"]


def test_dict_without_metric_is_a_failure_and_sweep_overrides_are_rejected(tmp_path):
    run_app(tmp_path, "hydra.sweeper.n_trials=1", "as_dict=true")
    (t,) = trials(tmp_path)
    assert t.state == TrialState.FAIL and "hydra.sweeper.metric" in t.user_attrs["error"]

    r = run_app(tmp_path, "hydra.sweeper.n_trials=2", "fail_trial=0,1", sweep="s2", check=False)
    assert r.returncode != 0 and "not supported" in r.stderr + r.stdout


def test_search_space_syntax_and_job_api_outside_a_sweep(monkeypatch):
    from hydra_plugins.dbfly_optuna_sweeper import report, should_prune
    from hydra_plugins.dbfly_optuna_sweeper.dbfly_optuna_sweeper import _fmt_value, parse_search_space
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    assert parse_search_space("lr", "float(1e-5, 1e-3, log=true)") == FloatDistribution(1e-5, 1e-3, log=True)
    assert parse_search_space("w", "float(0, 1, step=0.25)") == FloatDistribution(0, 1, step=0.25)
    assert parse_search_space("r", "int(4, 16, step=4)") == IntDistribution(4, 16, step=4)
    assert parse_search_space("b", "choice(8, 16, 32)") == CategoricalDistribution([8, 16, 32])
    assert parse_search_space("d", "choice(paper, release)") == CategoricalDistribution(["paper", "release"])
    assert parse_search_space("q", "choice('a, b', true, null, '1')").choices == ("a, b", True, None, "1")
    for bad in ("uniform(0, 1)", "float(0)", "int(0.5, 2)", "float(0, 1, lg=true)", "choice()"):
        with pytest.raises(ValueError):
            parse_search_space("k", bad)
    assert [_fmt_value(v) for v in (3, 1e-05, True, None, "paper", "1", "a b")] == [
        "3", "1e-05", "true", "null", "paper", "'1'", "'a b'"]
    for k in ("DBFLY_OPTUNA_STORAGE", "DBFLY_OPTUNA_STUDY", "DBFLY_OPTUNA_TRIAL"):
        monkeypatch.delenv(k, raising=False)
    report(0, math.pi)  # no-op
    assert should_prune() is False

"""MLflow tracking: parent/nested runs, job logging, concurrency, Lightning logger (tmp SQLite store)."""
import json
import multiprocessing as mp
import pickle
from pathlib import Path

import pytest
from mlflow import MlflowClient
from omegaconf import OmegaConf

from dbfly.tracking import mlflow_log as ml

END_REASONS = ("stop", "collision", "no_progress", "step_limit", "sim_error")
FLAGS = {"name": "full", "fields": ("target_direction", "diagnosis", "action", "stop"), "corridor": True,
         "stop_label": "convergence", "stop_policy": "model", "sampling": True}


def _record(split, i, success):
    return {"id": f"{split}-{i:05d}", "split": split, "success": success, "oracle_success": success or i % 2 == 0,
            "final_distance": 2.0 + i, "path_length": 30.0 + i, "expert_path_length": 28.0, "steps": 10 + i,
            "end_reason": "stop" if success else "collision", "parse_failures": i % 2,
            "positions": [[0.0, 0.0, -20.0]] * 3, "decisions": [{"stop": False}] * 2}


def _split_metrics(recs, sr_lo):
    n = len(recs)
    ends = dict.fromkeys(END_REASONS, 0)
    for r in recs:
        ends[r["end_reason"]] += 1
    sr = 100.0 * sum(r["success"] for r in recs) / n
    return {"N": n, "SR": sr, "OSR": 100.0 * sum(r["oracle_success"] for r in recs) / n, "NE": 3.25, "SPL": sr * 0.9,
            "protocol": "dbfly", "end_reasons": ends, "parse_failures": sum(r["parse_failures"] for r in recs),
            "fallbacks": {"clip": 2}, "SR_ci": [sr_lo, min(100.0, sr + 10)], "OSR_ci": [1.0, 2.0],
            "SPL_ci": [0.5, 0.75]}


def make_job_dir(root, name, successes, recordings=0, adapter=True, label_stats=False):
    """A fake finished job: records/<split>.jsonl, metrics.json, recordings, adapter, config.json."""
    d = root / name
    (d / "records").mkdir(parents=True)
    metrics = {}
    for split, succ in successes.items():
        recs = [_record(split, i, s) for i, s in enumerate(succ)]
        (d / "records" / f"{split}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
        metrics[split] = _split_metrics(recs, sr_lo=float(len(recs)))
        for i in range(recordings):
            (d / "recordings" / split).mkdir(parents=True, exist_ok=True)
            (d / "recordings" / split / f"{split}-{i:05d}.rrd").write_bytes(b"RRF2fake" + bytes([i]))
    metrics["overall"] = _split_metrics([_record(s, i, x) for s, v in successes.items() for i, x in enumerate(v)], 0.0)
    (d / "metrics.json").write_text(json.dumps(metrics))
    if adapter:
        (d / "adapter").mkdir()
        (d / "adapter" / "adapter_config.json").write_text('{"r": 8}')
        (d / "adapter" / "adapter_model.safetensors").write_bytes(b"\0" * 64)
    if label_stats:
        (d / "label_stats.json").write_text(json.dumps({
            "_config": {"variant": "full"},
            "train": {"episodes": 4, "labels": {"stop": {"yes": 3, "no": 9}}}}))
    return d, metrics


def _config(seed, variant="full"):
    return {"seed": seed, "variant": {"name": variant, "fields": list(FLAGS["fields"]), "corridor": True},
            "trainer": {"max_steps": 3, "precision": "32"}, "prompt": {"long": "x" * 7000},
            "deliberation": {"overrides": {}}}


@pytest.fixture()
def store(tmp_path):
    uri = ml.tracking_uri(None, tmp_path / "logs")
    return uri, tmp_path


def _children(client, parent):
    exp = client.get_run(parent).info.experiment_id
    return client.search_runs([exp], f"tags.mlflow.parentRunId = '{parent}'")


def test_uris_and_markers(tmp_path, monkeypatch):
    uri = ml.tracking_uri(None, tmp_path / "a" / "logs")
    assert uri == f"sqlite:///{(tmp_path / 'a' / 'logs').resolve()}/mlflow.db" and uri.startswith("sqlite:////")
    assert (tmp_path / "a" / "logs").is_dir()
    assert ml.tracking_uri("http://mlflow.example:5000", tmp_path) == "http://mlflow.example:5000"
    assert ml.artifact_root(tmp_path / "x") == (tmp_path / "x").resolve().as_uri() + "/mlartifacts"
    assert ml.read_parent_marker(tmp_path) is None
    ml.write_parent_marker(tmp_path / "sweep", "abc123")
    assert ml.read_parent_marker(tmp_path / "sweep") == "abc123"
    monkeypatch.delenv(ml.PARENT_ENV, raising=False)
    assert ml.parent_run_id(tmp_path / "sweep") == "abc123" and ml.parent_run_id() is None
    monkeypatch.setenv(ml.PARENT_ENV, "fromenv")
    assert ml.parent_run_id(tmp_path / "sweep") == "fromenv"


def test_git_revision(tmp_path):
    assert ml.git_revision(tmp_path) is None
    sha, sha2 = "a" * 40, "b" * 40
    repo = tmp_path / "repo"
    (repo / ".git" / "refs" / "heads").mkdir(parents=True)
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (repo / ".git" / "refs" / "heads" / "main").write_text(sha + "\n")
    (repo / "src" / "pkg").mkdir(parents=True)
    assert ml.git_revision(repo / "src" / "pkg") == sha
    (repo / ".git" / "refs" / "heads" / "main").unlink()
    (repo / ".git" / "packed-refs").write_text(f"# pack-refs with: peeled\n{sha2} refs/heads/main\n")
    assert ml.git_revision(repo) == sha2
    (repo / ".git" / "HEAD").write_text(sha + "\n")  # detached
    assert ml.git_revision(repo) == sha
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/unborn\n")
    assert ml.git_revision(repo) is None


def test_flatten_metrics():
    m = ml.flatten_metrics({"test": {"SR": 50.0, "NE": None, "protocol": "dbfly", "SR_ci": [40.0, 60.0],
                                     "end_reasons": {"collision": 3}, "fallbacks": {"a b!": 1}, "splits": ["x"]}})
    assert m == {"test/SR": 50.0, "test/SR_ci_lo": 40.0, "test/SR_ci_hi": 60.0,
                 "test/end_reason/collision": 3.0, "test/fallback/a b_": 1.0}


def test_sweep_logging(store):
    uri, tmp = store
    client = MlflowClient(uri)
    parent = ml.create_parent_run(uri, "dbfly-test", "ablation", tags={"study": "table3"})
    ml.write_parent_marker(tmp / "sweep", parent)
    jobs = {"full_s0": ({"test": [True, False, True, True], "unobject": [False, True]}, 0, "full"),
            "wo_cv_s1": ({"test": [False, False, True, False], "unobject": [False, False]}, 1, "wo_cv")}
    logged = {}
    for name, (succ, seed, variant) in jobs.items():
        d, metrics = make_job_dir(tmp / "jobs", name, succ, recordings=7 if seed == 0 else 0,
                                  label_stats=seed == 0, adapter=seed == 0)
        rid = ml.start_job_run(uri, "ignored-uses-parent-exp", name, parent_run_id=ml.read_parent_marker(tmp / "sweep"))
        flags = dict(FLAGS, name=variant)
        cfg = _config(seed, variant) if seed == 0 else OmegaConf.create(_config(seed, variant))
        s = ml.log_job(uri, rid, d, cfg, variant_flags=flags, git_rev="c" * 40, recordings_max=5)
        ml.finish_run(uri, rid)
        logged[name] = (rid, metrics, s, flags)

    kids = _children(client, parent)
    assert sorted(r.info.run_name for r in kids) == sorted(jobs)
    assert all(r.info.status == "FINISHED" for r in kids)
    assert client.get_run(parent).info.status == "RUNNING"
    for name, (rid, metrics, s, flags) in logged.items():
        run = client.get_run(rid)
        assert run.info.experiment_id == client.get_run(parent).info.experiment_id
        got = run.data.metrics
        for split in ("test", "unobject", "overall"):
            m = metrics[split]
            for k in ("SR", "OSR", "NE", "SPL", "N", "parse_failures"):
                assert got[f"{split}/{k}"] == pytest.approx(m[k])
            assert got[f"{split}/SR_ci_lo"] == m["SR_ci"][0] and got[f"{split}/SR_ci_hi"] == m["SR_ci"][1]
            assert got[f"{split}/end_reason/collision"] == m["end_reasons"]["collision"]
            assert got[f"{split}/fallback/clip"] == 2
        p = run.data.params
        assert p["variant.name"] == flags["name"] and p["variant.corridor"] == "True"
        assert json.loads(p["variant.fields"]) == list(FLAGS["fields"])
        assert p["seed"] == str(jobs[name][1])
        assert p["trainer.max_steps"] == "3" and p["deliberation.overrides"] == "{}"
        assert len(p["prompt.long"]) == 6000 and s["params_truncated"] == ["prompt.long"]
        assert run.data.tags[ml.GIT_TAG] == "c" * 40 and run.data.tags["dbfly.role"] == "job"
        top = {f.path for f in client.list_artifacts(rid)}
        assert {"config.json", "metrics.json", "records", "episodes_test.json", "episodes_unobject.json"} <= top
        records = {f.path for f in client.list_artifacts(rid, "records")}
        assert records == {"records/test.jsonl", "records/unobject.jsonl"}
        exp = run.info.experiment_id
        table = client.load_table(exp, "episodes_test.json", run_ids=[rid])
        assert list(table.columns) == list(ml.EPISODE_COLUMNS) and len(table) == 4
        assert list(table["success"]) == jobs[name][0]["test"]
        assert "positions" not in table.columns
        (tmp / "dl" / rid).mkdir(parents=True)
        cfg_back = json.loads(Path(client.download_artifacts(rid, "config.json", str(tmp / "dl" / rid))).read_text())
        assert cfg_back["prompt"]["long"] == "x" * 7000

    rid, _, s, _ = logged["full_s0"]
    assert s["recordings"]["test"] == [f"test-{i:05d}.rrd" for i in range(5)] and s["recordings_total"]["test"] == 7
    rec = {f.path for f in client.list_artifacts(rid, "recordings/test")}
    assert rec == {f"recordings/test/test-{i:05d}.rrd" for i in range(5)}
    assert {"adapter", "label_stats.json", "label_stats_table.json", "recordings.json"} <= {
        f.path for f in client.list_artifacts(rid)}
    assert {f.path for f in client.list_artifacts(rid, "adapter")} == {
        "adapter/adapter_config.json", "adapter/adapter_model.safetensors"}
    stats = client.load_table(client.get_run(rid).info.experiment_id, "label_stats_table.json", run_ids=[rid])
    assert stats.query("field == 'labels/stop' and label == 'yes'")["value"].tolist() == [3]
    rid2, _, s2, _ = logged["wo_cv_s1"]
    assert s2["recordings"] == {} and "adapter" not in {f.path for f in client.list_artifacts(rid2)}

    # logging the same job again: no duplicated table rows, no param errors
    d = tmp / "jobs" / "full_s0"
    ml.log_job(uri, rid, d, _config(0), variant_flags=FLAGS)
    assert len(client.load_table(client.get_run(rid).info.experiment_id, "episodes_test.json", run_ids=[rid])) == 4

    df = ml.read_sweep(uri, parent)
    assert len(df) == 2 and list(df["run_name"]) == ["full_s0", "wo_cv_s1"]
    assert list(df["variant"]) == ["full", "wo_cv"] and list(df["seed"]) == ["0", "1"]
    assert list(df["metrics.test/SR"]) == [logged[n][1]["test"]["SR"] for n in ("full_s0", "wo_cv_s1")]


def _worker(uri, fresh_uri, parent, job_dir, k, barrier, out):
    barrier.wait(timeout=60)
    exp = ml.get_or_create_experiment(fresh_uri, "race-exp")  # concurrent schema + experiment creation
    rid = ml.start_job_run(uri, "dbfly-test", f"job{k}", parent_run_id=parent, tags={"k": str(k)})
    ml.log_job(uri, rid, job_dir, _config(k), variant_flags=dict(FLAGS, name=f"v{k}"))
    ml.finish_run(uri, rid)
    out.put((k, rid, exp))


def test_parallel_jobs_same_sqlite(store):
    uri, tmp = store
    parent = ml.create_parent_run(uri, "dbfly-test", "parallel")
    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(4), ctx.Queue()
    dirs = [make_job_dir(tmp / "jobs", f"j{k}", {"test": [k % 2 == 0, True, False]}, recordings=1)[0] for k in range(4)]
    fresh = ml.tracking_uri(None, tmp / "fresh")  # a database nobody has opened yet
    procs = [ctx.Process(target=_worker, args=(uri, fresh, parent, dirs[k], k, barrier, out)) for k in range(4)]
    for p in procs:
        p.start()
    results = [out.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    client = MlflowClient(uri)
    kids = _children(client, parent)
    assert sorted(r.info.run_name for r in kids) == [f"job{k}" for k in range(4)]
    assert len({e for _, _, e in results}) == 1
    assert [e.name for e in MlflowClient(fresh).search_experiments()].count("race-exp") == 1
    for r in kids:
        assert r.info.status == "FINISHED" and r.data.params["variant.name"] == f"v{r.data.tags['k']}"
        assert r.data.metrics["test/N"] == 3


def test_lightning_logger_writes_into_run(store):
    uri, _ = store
    rid = ml.start_job_run(uri, "dbfly-test", "train")
    logger = ml.lightning_logger(uri, rid)
    logger.log_metrics({"train/loss": 0.5}, step=3)
    logger.log_hyperparams({"lr": 1e-4})
    logger.finalize("success")  # leaves the run open for evaluation
    client = MlflowClient(uri)
    hist = client.get_metric_history(rid, "train/loss")
    assert [(m.value, m.step) for m in hist] == [(0.5, 3)]
    run = client.get_run(rid)
    assert run.data.params["lr"] == "0.0001" and run.info.status == "RUNNING" and logger.run_id == rid
    assert pickle.loads(pickle.dumps(logger)).run_id == rid  # e.g. for spawned DDP workers
    ml.finish_run(uri, rid, "FAILED")
    assert client.get_run(rid).info.status == "FAILED"


def test_retry_on_locked_only(monkeypatch):
    monkeypatch.setattr(ml.time, "sleep", lambda s: None)
    calls = []

    def flaky():
        calls.append(1)
        if len(calls) < 3:
            raise RuntimeError("(sqlite3.OperationalError) database is locked")
        return "ok"

    assert ml.retry(flaky) == "ok" and len(calls) == 3

    def broken():
        calls.append(1)
        raise ValueError("no such table")

    calls.clear()
    with pytest.raises(ValueError):
        ml.retry(broken)
    assert len(calls) == 1


# ------------------------------------------------------- jobs.py: the configured experiment
def _job_cfg(log_dir, experiment, name, study=None, sweep_dir=None):
    """The nodes of a dbfly-train config that JobTracker / SweepCallback read."""
    d = {"seed": 0, "job_name": name, "variant": {**FLAGS, "fields": list(FLAGS["fields"])},
         "tracking": {"enabled": True, "uri": None, "log_dir": str(log_dir), "experiment": experiment,
                      "recordings_max": 0}}
    if study is not None:
        d["study"] = study
    if sweep_dir is not None:
        d["hydra"] = {"sweep": {"dir": str(sweep_dir)}}
    return OmegaConf.create(d)


def _experiment_names(uri):
    return {e.experiment_id: e.name for e in MlflowClient(uri).search_experiments()}


def test_standalone_job_lands_in_configured_experiment(tmp_path, monkeypatch):
    from dbfly.tracking import jobs

    monkeypatch.delenv(jobs.PARENT_ENV, raising=False)
    monkeypatch.setattr(jobs, "sweep_dir", lambda: None)
    logs = tmp_path / "logs"
    MlflowClient(ml.tracking_uri(None, logs)).create_experiment("other")  # ids are not 0 / 1 by luck
    d, _ = make_job_dir(tmp_path, "job", {"test": [True, False]})
    tracker = jobs.JobTracker(_job_cfg(logs, "my-study", "full-seed0"), d)
    tracker.finish(ok=True)
    names = _experiment_names(tracker.uri)
    run = MlflowClient(tracker.uri).get_run(tracker.run_id)
    assert names[run.info.experiment_id] == "my-study" and run.info.status == "FINISHED"
    assert sorted(names.values()) == ["Default", "my-study", "other"]


def test_sweep_jobs_land_in_configured_experiment(tmp_path, monkeypatch):
    from dbfly.tracking import jobs

    monkeypatch.delenv(jobs.PARENT_ENV, raising=False)
    logs, sweep = tmp_path / "logs", tmp_path / "sweep"
    cb = jobs.SweepCallback()
    cb.on_multirun_start(_job_cfg(logs, "demo", None, study="demo", sweep_dir=sweep))
    monkeypatch.setattr(jobs, "sweep_dir", lambda: sweep)  # what HydraConfig says inside a multirun job
    kids = []
    for k in range(2):
        d, _ = make_job_dir(tmp_path / "jobs", f"j{k}", {"test": [True]})
        t = jobs.JobTracker(_job_cfg(logs, "demo", f"full-seed{k}", study="demo"), d)
        t.finish(ok=True)
        kids.append(t.run_id)
    cb.on_multirun_end(None)
    uri = ml.tracking_uri(None, logs)
    client, names = MlflowClient(uri), _experiment_names(uri)
    parent = ml.read_parent_marker(sweep)
    for rid in [parent, *kids]:
        assert names[client.get_run(rid).info.experiment_id] == "demo"
    assert sorted(names.values()) == ["Default", "demo"]
    assert sorted(r.info.run_name for r in _children(client, parent)) == ["full-seed0", "full-seed1"]


def test_train_multirun_lands_in_configured_experiment(tiny_bench, tmp_path):
    """dbfly-train end to end (two baseline jobs, nothing trained): Hydra's callback and the jobs."""
    import subprocess
    import sys

    logs, sweep = tmp_path / "logs", tmp_path / "sweep"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "job=fixed,random", f"data.root={tiny_bench}",
                        f"paths.log_dir={logs}", f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}",
                        "model.pretrain.enabled=false", "eval.max_steps=3", "train.eval_splits=test", "+study=e2e",
                        "threads=1", "eval.progress=false", "--multirun"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    uri = ml.tracking_uri(None, logs)
    client, names = MlflowClient(uri), _experiment_names(uri)
    runs = client.search_runs(list(names))
    assert sorted(r.info.run_name for r in runs) == ["e2e", "fixed", "random"]
    assert {r.info.status for r in runs} == {"FINISHED"}
    assert {names[r.info.experiment_id] for r in runs} == {"e2e"} and sorted(names.values()) == ["Default", "e2e"]


def test_eval_runs_are_tracked_in_the_configured_experiment(tiny_bench, tmp_path):
    """dbfly-eval: one MLflow run per evaluation, with its metrics; tracking=none writes nothing."""
    import subprocess
    import sys

    logs = tmp_path / "logs"
    base = [sys.executable, "-m", "dbfly.cli.eval", "policy=random", f"data.root={tiny_bench}", "data.split=test",
            f"paths.log_dir={logs}", "eval.rerun=none", "eval.progress=false", "eval.n_boot=10"]
    r = subprocess.run(base + ["tracking.experiment=evals", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    uri = ml.tracking_uri(None, logs)
    names = _experiment_names(uri)
    runs = MlflowClient(uri).search_runs(list(names))
    assert [x.info.run_name for x in runs] == ["eval-random-seed42"] and names[runs[0].info.experiment_id] == "evals"
    assert runs[0].info.status == "FINISHED" and runs[0].data.tags["dbfly.app"] == "dbfly-eval"
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    logged = {k: v for k, v in runs[0].data.metrics.items() if "SR" in k and "test" in k}
    assert metrics["test"]["SR"] in logged.values()
    r = subprocess.run(base + ["tracking=none", f"paths.log_dir={tmp_path / 'off'}", f"hydra.run.dir={tmp_path / 'r2'}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not (tmp_path / "off").exists()


def test_multirun_parent_is_created_with_the_default_paths(tmp_path):
    """Regression: with the default paths (log_dir under ${hydra:runtime.cwd}, nothing on the command
    line), the sweep callback ran before Hydra's config was set, raised, and Hydra turned it into a
    warning: every job of `experiment=learner_levers` ran with no parent run. A Hydra app on the real
    dbfly-train config (its callback included) with a task that only reads what a job would read."""
    import subprocess
    import sys

    from dbfly.cli.common import CONFIG_DIR

    app = tmp_path / "app.py"
    app.write_text(
        "import hydra\n"
        f"@hydra.main(config_path={str(CONFIG_DIR)!r}, config_name='train_app', version_base=None)\n"
        "def main(cfg):\n"
        "    from dbfly.tracking.jobs import sweep_dir\n"
        "    from dbfly.tracking.mlflow_log import read_parent_marker\n"
        "    print('PARENT', read_parent_marker(sweep_dir()))\n"
        "main()\n")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("DBFLY_ROOT", "DBFLY_MLFLOW_PARENT_RUN_ID")}
    r = subprocess.run([sys.executable, str(app), "experiment=learner_levers", 'hydra.sweeper.rows=["job=random"]',
                        "hydra.sweeper.params.seed=1", "hydra.sweep.dir=sweep"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "SweepCallback.on_multirun_start raised" not in r.stderr
    parent = ml.read_parent_marker(tmp_path / "sweep")
    assert parent and f"PARENT {parent}" in r.stdout
    client = MlflowClient(ml.tracking_uri(None, tmp_path / "outputs" / "logs"))  # the default log_dir under the cwd
    assert client.get_run(parent).info.run_name == "learner_levers"


@pytest.mark.parametrize("how, status", [("raise", "FAILED"), ("sigterm", "KILLED"), ("ok", "FINISHED"),
                                         ("child_sigterm", "FINISHED")])
def test_a_stopped_sweep_does_not_leave_its_parent_running(tmp_path, how, status):
    """A Hydra app on the real dbfly-train config (its callback included) whose first job raises, or
    whose process gets SIGTERM (pkill), or which ends normally: the parent run's final status. Regression: a
    forked child ended by SIGTERM (the prefetch pool's workers, Pool.terminate()) marked the parent KILLED
    while the sweep went on; the parent must stay RUNNING until the sweep ends it FINISHED."""
    import os
    import signal
    import subprocess
    import sys

    from dbfly.cli.common import CONFIG_DIR

    app = tmp_path / "app.py"
    app.write_text(
        "import os, signal, sys\n"
        "import hydra\n"
        "MODE = sys.argv.pop(1)  # before Hydra parses the overrides\n"
        f"@hydra.main(config_path={str(CONFIG_DIR)!r}, config_name='train_app', version_base=None)\n"
        "def main(cfg):\n"
        "    if MODE == 'raise':\n"
        "        raise RuntimeError('job failed')\n"
        "    if MODE == 'sigterm':\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "    if MODE == 'child_sigterm':\n"
        "        import time\n"
        "        from dbfly.tracking import mlflow_log as ml\n"
        "        from mlflow.tracking import MlflowClient\n"
        "        from hydra.core.hydra_config import HydraConfig\n"
        "        pid = os.fork()\n"
        "        if pid == 0:\n"
        "            time.sleep(60)\n"
        "            os._exit(0)\n"
        "        time.sleep(0.5)\n"
        "        os.kill(pid, signal.SIGTERM)\n"
        "        _, st = os.waitpid(pid, 0)\n"
        "        assert os.WIFSIGNALED(st) and os.WTERMSIG(st) == signal.SIGTERM, st\n"
        "        sweep = HydraConfig.get().sweep.dir\n"
        "        uri = ml.tracking_uri(cfg.tracking.uri, cfg.tracking.log_dir)\n"
        "        print('PARENT_DURING', MlflowClient(uri).get_run(ml.read_parent_marker(sweep)).info.status)\n"
        "main()\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DBFLY_ROOT", "DBFLY_MLFLOW_PARENT_RUN_ID")}
    r = subprocess.run([sys.executable, str(app), how, "experiment=learner_levers", 'hydra.sweeper.rows=["job=random"]',
                        "hydra.sweeper.params.seed=1", "hydra.sweep.dir=sweep"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    expect_rc = {"raise": 1, "sigterm": -signal.SIGTERM, "ok": 0, "child_sigterm": 0}[how]
    assert r.returncode == expect_rc, r.stderr[-3000:]
    if how == "child_sigterm":
        assert "PARENT_DURING RUNNING" in r.stdout and "ended KILLED" not in r.stderr + r.stdout, r.stdout + r.stderr[-2000:]
    parent = ml.read_parent_marker(tmp_path / "sweep")
    client = MlflowClient(ml.tracking_uri(None, tmp_path / "outputs" / "logs"))
    assert client.get_run(parent).info.status == status

"""Issue 13, runs and records: nothing silently wrong, nothing lost (one test per probe)."""
import json
import math
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from dbfly.data.errors import DatasetError
from dbfly.evaluation.metrics import load_records
from dbfly.evaluation.records import RecordWriter
from dbfly.evaluation.rollout import EvalSettings
from dbfly.evaluation.runner import evaluate, metrics_from_run
from dbfly.policy.baselines import ExpertPolicy, RandomPolicy
from dbfly.sim.procedural import ProceduralSimulator

REPO = Path(__file__).resolve().parents[1]


def sim():
    return ProceduralSimulator(image_size=32)


def dbfly_eval(*args, timeout=300):
    """(returncode, stdout + stderr); a timeout guards the probes that used to spin forever."""
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "tracking=none", *args], capture_output=True, text=True,
                       timeout=timeout)
    return r.returncode, r.stdout + r.stderr


# ------------------------------------------------------------------ 1. settings by key
@pytest.mark.parametrize("key,value", [("batch_size", 0), ("batch_size", -2), ("max_steps", 0),
                                       ("no_progress_steps", 0), ("success_radius", 0.0),
                                       ("success_radius", -1.0), ("success_radius", math.nan), ("num_shards", 0)])
def test_invalid_eval_setting_is_refused_by_its_key(key, value):
    with pytest.raises(ValueError, match=rf"eval\.{key}="):
        EvalSettings(**{key: value})


def test_cli_batch_size_zero_fails_fast_before_flying(tiny_bench, tmp_path):
    rc, out = dbfly_eval("policy=random", f"data.root={tiny_bench}", "data.split=test", "eval.batch_size=0",
                         "eval.progress=false", f"hydra.run.dir={tmp_path}", timeout=120)
    assert rc != 0 and "eval.batch_size=0" in out
    assert not (tmp_path / "records").exists()
    rc, out = dbfly_eval("policy=random", f"data.root={tiny_bench}", "eval.num_shards=0", f"hydra.run.dir={tmp_path}",
                         timeout=120)
    assert rc != 0 and "eval.num_shards=0" in out


# ------------------------------------------------------------------ 2. one evaluator per run directory
HOLDER = textwrap.dedent("""
    import sys, time
    from dbfly.evaluation.rollout import EvalSettings
    from dbfly.evaluation.runner import evaluate
    from dbfly.policy.baselines import RandomPolicy
    from dbfly.sim.procedural import ProceduralSimulator

    class Slow(RandomPolicy):
        def act(self, batch):
            print("flying", flush=True)
            time.sleep(0.5)
            return super().act(batch)

    evaluate(Slow(seed=0), lambda: ProceduralSimulator(image_size=32), sys.argv[1], ["test"], sys.argv[2],
             EvalSettings(batch_size=1, rerun="none"), progress=False, n_boot=10)
""")


def test_second_evaluation_into_a_busy_run_dir_is_refused_naming_the_holder(tiny_bench, tmp_path):
    from dbfly.evaluation.run_guard import RunDirBusy

    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tiny_bench), str(run)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "flying"  # the first run is under way
        with pytest.raises(RunDirBusy, match=rf"pid {holder.pid}\b"):
            evaluate(RandomPolicy(seed=1), sim, tiny_bench, ["test"], run, EvalSettings(rerun="none"),
                     progress=False, n_boot=10)
    finally:
        holder.kill()
        holder.wait()
    # the holder died: the kernel dropped its lock, the run resumes; every id written once
    evaluate(RandomPolicy(seed=0), sim, tiny_bench, ["test"], run, EvalSettings(rerun="none"), progress=False, n_boot=10)
    ids = [json.loads(x)["id"] for x in (run / "records" / "test.jsonl").read_text().splitlines()]
    assert len(ids) == len(set(ids)) == 6


# ------------------------------------------------------------------ 3. resume fingerprint
def test_resume_under_another_policy_is_refused_with_the_difference_named(tiny_bench, tmp_path):
    common = [f"data.root={tiny_bench}", "data.split=test", "eval.rerun=none", "eval.progress=false",
              f"hydra.run.dir={tmp_path}"]
    rc, out = dbfly_eval("policy=random", *common)
    assert rc == 0, out
    rec = tmp_path / "records" / "test.jsonl"
    lines = rec.read_text().splitlines(keepends=True)
    rec.write_text("".join(lines[:2]))  # a run killed after two episodes
    rc, out = dbfly_eval("policy=expert", *common)
    assert rc != 0 and "policy.name: 'random' -> 'expert'" in out
    assert rec.read_text() == "".join(lines[:2])  # nothing written, nothing lost
    rc, out = dbfly_eval("policy=expert", "eval.resume=force", *common)  # asked for explicitly: noted
    assert rc == 0, out
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["test"]["N"] == 6 and any("policy.name" in d for d in m["test"]["resumed_with_other_settings"])


def test_same_settings_resume_and_records_without_fingerprint(tmp_path):
    from dbfly.evaluation.run_guard import FingerprintMismatch, check_fingerprint, fingerprint_diff

    fp = {"policy": {"name": "random", "seed": 0}, "eval": {"max_steps": 100}}
    assert check_fingerprint(tmp_path, fp) == []  # a fresh run stores it
    (tmp_path / "records" / "test.jsonl").write_text('{"id": "a", "split": "test"}\n')
    assert check_fingerprint(tmp_path, fp) == []  # the same settings resume
    with pytest.raises(FingerprintMismatch, match=r"eval\.max_steps: 100 -> 50"):
        check_fingerprint(tmp_path, {**fp, "eval": {"max_steps": 50}})
    (tmp_path / "records" / "fingerprint.json").unlink()  # records from before fingerprints
    with pytest.raises(FingerprintMismatch, match="no fingerprint.json"):
        check_fingerprint(tmp_path, fp)
    assert fingerprint_diff({"a": {"b": 1}}, {"a": {"c": 1}}) == ["a.b: 1 -> '<absent>'", "a.c: '<absent>' -> 1"]


# ------------------------------------------------------------------ 4. metrics in a fixed order
def test_metrics_do_not_depend_on_record_order(tiny_bench, tmp_path):
    evaluate(ExpertPolicy(), sim, tiny_bench, ["test"], tmp_path / "a", EvalSettings(rerun="none"), progress=False,
             n_boot=500)
    lines = (tmp_path / "a" / "records" / "test.jsonl").read_text().splitlines(keepends=True)
    (tmp_path / "b" / "records").mkdir(parents=True)
    (tmp_path / "b" / "records" / "test.jsonl").write_text("".join(lines[3:] + lines[:3]))  # as a resume leaves them
    a, b = metrics_from_run(tmp_path / "a", n_boot=500), metrics_from_run(tmp_path / "b", n_boot=500)
    assert len({round(json.loads(x)["path_length"], 3) for x in lines}) > 1  # SPL varies: its interval sees order
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


# ------------------------------------------------------------------ 5. non-UTF8 in records
def test_non_utf8_record_line_names_file_and_line(tmp_path):
    path = tmp_path / "records" / "test.jsonl"
    path.parent.mkdir()
    path.write_bytes(b'{"id": "a", "split": "test"}\n{"id": "b\xff", "split": "test"}\n')
    with pytest.raises(ValueError, match=rf"{path}:2: malformed record"):
        RecordWriter(path)
    with pytest.raises(ValueError, match=rf"{path}:2: malformed record"):
        load_records(tmp_path)
    assert path.read_bytes().count(b"\n") == 2  # nothing cut


# ------------------------------------------------------------------ 6. a recording that cannot be written
def test_lone_surrogate_instruction_is_recorded(tmp_path):
    from dbfly.tracking.rerun_log import record_episode

    rec = {"id": "e1", "split": "test", "instruction": "fly to the \ud800 car", "positions": [[0, 0, -5], [1, 0, -5]],
           "decisions": [{"raw": "x\udc80", "stop": False, "parse_ok": True}], "success": False}
    out = record_episode(tmp_path / "e1.rrd", rec, instruction="fly to the \ud800 car")
    assert out.exists() and out.stat().st_size > 0


def test_failed_recording_is_counted_never_ends_the_run_and_is_reported_after_resume(tiny_bench, tmp_path, monkeypatch):
    import dbfly.tracking.rerun_log as rl

    real = rl.record_episode
    bad = sorted(p.name for p in (Path(tiny_bench) / "test").glob("*/*"))[0]

    def flaky(path, record, **kw):
        if record["id"] == bad:
            raise UnicodeEncodeError("utf-8", "\ud800", 0, 1, "surrogates not allowed")
        return real(path, record, **kw)

    monkeypatch.setattr(rl, "record_episode", flaky)
    s = EvalSettings(rerun="all")
    m = evaluate(RandomPolicy(seed=0), sim, tiny_bench, ["test"], tmp_path, s, progress=False, n_boot=10,
                 write_recording=rl.record_episode)
    assert m["test"]["N"] == 6  # the run went on
    assert [x.split(":")[0] for x in m["test"]["recordings_failed"]] == [f"test/{bad}"]
    assert m["test"]["recordings_missing"] == [f"test/{bad}"]
    assert len(list((tmp_path / "recordings" / "test").glob("*.rrd"))) == 5
    monkeypatch.setattr(rl, "record_episode", real)
    again = evaluate(RandomPolicy(seed=0), sim, tiny_bench, ["test"], tmp_path, s, progress=False, n_boot=10,
                     write_recording=rl.record_episode)
    assert again["test"]["recordings_failed"] == [] and again["test"]["recordings_missing"] == [f"test/{bad}"]


# ------------------------------------------------------------------ 7. skips shown, missing splits first
def _copy_bench(src, dst) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_skipped_episodes_are_printed_and_logged(tiny_bench, tmp_path):
    bench = _copy_bench(tiny_bench, tmp_path / "bench")
    victim = sorted((bench / "test").glob("*/*"))[0]
    (victim / "mark.json").unlink()
    run = tmp_path / "run"
    rc, out = dbfly_eval("policy=random", f"data.root={bench}", "data.split=test", "data.skip_invalid=true",
                         "eval.rerun=none", "eval.progress=false", f"hydra.run.dir={run}")
    assert rc == 0, out
    assert "missing_file" in out and str(victim) in out
    logs = "".join(p.read_text() for p in run.glob("*.log"))
    assert "missing_file" in logs and str(victim) in logs
    m = json.loads((run / "metrics.json").read_text())
    assert m["test"]["N"] == 5 and m["test"]["load_skipped"] == {"missing_file": 1}
    assert any(str(victim) in x for x in m["test"]["load_skipped_files"])


def test_missing_split_is_reported_before_any_episode_flies(tiny_bench, tmp_path):
    bench = _copy_bench(tiny_bench, tmp_path / "bench")
    shutil.rmtree(bench / "unobject")
    with pytest.raises(DatasetError, match="unobject"):
        evaluate(RandomPolicy(seed=0), sim, bench, ["test", "unobject", "unscene"], tmp_path / "run",
                 EvalSettings(rerun="none"), progress=False, n_boot=10)
    assert not (tmp_path / "run" / "records" / "test.jsonl").exists()

"""dbfly-eval reevaluate: a finished job's policy flown again on another benchmark, keeping the job's identity."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dbfly.cli.reevaluate import override_keys, refused_keys, run_name


def cli(module, *args):
    return subprocess.run([sys.executable, "-m", f"dbfly.cli.{module}", *args], capture_output=True, text=True)


def records(run, split="test"):
    return {r["id"]: r for r in map(json.loads, (run / "records" / f"{split}.jsonl").read_text().splitlines())}


def test_only_where_and_how_the_loop_runs_may_change():
    keys = override_keys(["+run=/r", "command=reevaluate", "data.root=/b", "eval.batch_size=50", "sim=airsim",
                          "tracking=none", "~threads", "variant=wo_s", "train.lr=1", "data.image_size=64",
                          "evaluation.x=1", "model.path=/m"])
    assert keys[:3] == ["run", "command", "data.root"] and keys[6] == "threads"
    # a prefix is a dotted parent, not a string prefix: evaluation.x is not under eval
    assert refused_keys(keys) == ["variant", "train.lr", "data.image_size", "evaluation.x", "model.path"]


def test_a_reevaluation_is_named_after_its_job():
    assert run_name("outputs/sweep/12_wo_s_seed42", "x") == "wo_s_seed42"
    assert run_name("/a/full_seed1", "x") == "full_seed1"
    assert run_name("", "full_seed42") == "full_seed42"


@pytest.fixture(scope="module")
def trained(tiny_bench, tmp_path_factory):
    """A trained tiny job and a random baseline job, evaluated on Test for 2 steps."""
    tmp = tmp_path_factory.mktemp("reeval")
    common = [f"data.root={tiny_bench}", "tracking=none", f"paths.cache_dir={tmp / 'cache'}", "train.eval_splits=test",
              "eval.max_steps=2", "eval.rerun=none", "eval.progress=false", "threads=1"]
    r = cli("train", "variant=full", "recipe=plain", *common, "model.pretrain.enabled=false", "train.max_train_samples=16",
            "+trainer.max_steps=3", "train.batch_size=4", "trainer.enable_progress_bar=false", "seed=7",
            f"hydra.run.dir={tmp / '3_full_seed7'}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    r = cli("train", "job=random", *common, f"hydra.run.dir={tmp / '0_random_seed42'}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return tmp


def test_reevaluating_on_the_same_benchmark_flies_the_same_records(trained, tiny_bench, tmp_path):
    run = trained / "3_full_seed7"
    r = cli("eval", "reevaluate", f"+run={run}", f"data.root={tiny_bench}", "tracking=none", "eval.batch_size=5",
            f"hydra.run.dir={tmp_path}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    own, again = records(run), records(tmp_path)
    assert set(own) == set(again) and len(own) == 6
    for i in own:  # greedy decoding from the same exported weights: the same flight, decision by decision
        assert again[i]["positions"] == own[i]["positions"] and again[i]["decisions"] == own[i]["decisions"], i
    src, cfg = json.loads((run / "config.json").read_text()), json.loads((tmp_path / "config.json").read_text())
    for k in ("variant", "seed", "train", "deliberation", "stop"):
        assert cfg.get(k) == src.get(k), k
    assert cfg["model"]["path"] == str((run / "model").resolve()) and cfg["command"] == "reevaluate"
    assert cfg["reevaluated_from"] == {"run": str(run.resolve()), "data_root": str(tiny_bench),
                                       "weights": str((run / "model").resolve())}
    assert cfg["eval"]["batch_size"] == 5 and cfg["eval"]["max_steps"] == 2  # the override, and the job's own


def test_reevaluating_on_another_benchmark_equals_evaluating_the_exported_model(trained, tmp_path):
    import yaml

    from dbfly.sim.benchmark import generate_benchmark

    conf = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf" / "benchmark" / "small.yaml").read_text())
    conf.update(splits={"train": 2, "test": 4, "unobject": 3, "unscene": 3}, workers=1, seed=11)
    other = tmp_path / "other"
    generate_benchmark(conf, other)
    run = trained / "3_full_seed7"
    r = cli("eval", "reevaluate", f"+run={run}", f"data.root={other}", "data.split=unobject", "tracking=none",
            f"hydra.run.dir={tmp_path / 'again'}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    # the second path: dbfly-eval of the exported model as the job's variant, seed, recipe (its answers' decimals)
    # and eval settings
    r = cli("eval", "policy=vlm", f"model.path={run / 'model'}", "variant=full", "seed=7", "recipe=plain",
            f"data.root={other}",
            "data.split=unobject", "eval.max_steps=2", "eval.rerun=none", "eval.progress=false", "tracking=none",
            f"hydra.run.dir={tmp_path / 'direct'}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    again, direct = records(tmp_path / "again", "unobject"), records(tmp_path / "direct", "unobject")
    assert len(again) == 3 and set(again) == set(direct)
    assert all(again[i]["positions"] == direct[i]["positions"] for i in again)
    assert not (tmp_path / "again" / "records" / "test.jsonl").exists()  # data.split chose the splits
    assert json.loads((tmp_path / "again" / "metrics.json").read_text())["unobject"]["N"] == 3


def test_a_study_reevaluates_as_a_multirun_that_dbfly_report_reads(trained, tiny_bench, tmp_path):
    from dbfly.report.runs import jobs_from_dirs

    runs = f"{trained / '3_full_seed7'},{trained / '0_random_seed42'}"
    r = cli("eval", "reevaluate", "-m", f"+run={runs}", f"data.root={tiny_bench}", "tracking=none",
            f"hydra.sweep.dir={tmp_path}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["0_full_seed7", "1_random_seed42"]
    jobs, missing = jobs_from_dirs([tmp_path / "0_full_seed7", tmp_path / "1_random_seed42"])
    assert missing == [] and sorted((j["key"], j["seed"]) for j in jobs) == [("full", 7), ("random", 42)]
    base = records(trained / "0_random_seed42")  # the seeded random baseline flies its own flights again
    assert {i: r["positions"] for i, r in records(tmp_path / "1_random_seed42").items()} == \
        {i: r["positions"] for i, r in base.items()}


def test_what_would_change_the_job_is_refused_by_name(trained, tiny_bench, tmp_path):
    run = trained / "3_full_seed7"
    r = cli("eval", "reevaluate", f"+run={run}", "variant=wo_s", "train.lr=1", f"data.root={tiny_bench}",
            "tracking=none", f"hydra.run.dir={tmp_path / 'a'}")
    assert r.returncode != 0 and "variant, train.lr would change the job that was trained" in r.stderr
    r = cli("eval", "reevaluate", f"+run={tmp_path}", "tracking=none", f"hydra.run.dir={tmp_path / 'b'}")
    assert r.returncode != 0 and "is not a finished dbfly-train job: no config.json" in r.stderr
    moved = tmp_path / "moved"
    shutil.copytree(run, moved, ignore=shutil.ignore_patterns("model"))
    r = cli("eval", "reevaluate", f"+run={moved}", "tracking=none", f"hydra.run.dir={tmp_path / 'c'}")
    assert r.returncode != 0 and "exported weights are missing" in r.stderr
    assert not (tmp_path / "c" / "records").exists()  # refused before anything is flown


def test_a_lora_job_is_reevaluated_from_its_adapter_on_its_base(tiny_bench, tmp_path):
    """The real setting's path (Qwen3-VL + LoRA): the job exported adapter/, and the re-evaluation applies it to
    the job's own base (model.path unchanged) and flies the job's records again."""
    run = tmp_path / "0_full_seed42"
    r = cli("train", "variant=full", "recipe=plain", "model.finetune=lora", f"data.root={tiny_bench}", "tracking=none",
            f"paths.cache_dir={tmp_path / 'cache'}", "model.pretrain.enabled=false", "train.max_train_samples=8",
            "+trainer.max_steps=2", "train.batch_size=4", "trainer.enable_progress_bar=false", "train.eval_splits=test",
            "eval.max_steps=2", "eval.rerun=none", "eval.progress=false", "threads=1", f"hydra.run.dir={run}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert (run / "adapter" / "adapter_config.json").is_file() and not (run / "model").exists()
    r = cli("eval", "reevaluate", f"+run={run}", f"data.root={tiny_bench}", "tracking=none",
            f"hydra.run.dir={tmp_path / 'again'}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    cfg = json.loads((tmp_path / "again" / "config.json").read_text())
    assert cfg["policy"]["adapter"] == str((run / "adapter").resolve())
    assert cfg["model"]["path"] == json.loads((run / "config.json").read_text())["model"]["path"]
    own, again = records(run), records(tmp_path / "again")
    assert set(own) == set(again) and all(again[i]["positions"] == own[i]["positions"] for i in own)
    (run / "adapter" / "adapter_config.json").unlink()
    r = cli("eval", "reevaluate", f"+run={run}", "tracking=none", f"hydra.run.dir={tmp_path / 'gone'}")
    assert r.returncode != 0 and f"no {(run / 'adapter' / 'adapter_config.json')}" in r.stderr

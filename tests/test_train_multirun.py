"""dbfly-train multiruns as a user starts them: the Optuna search (experiment=optuna_search) with
its Lightning pruning callback and the train.val_closed_loop objective, and the refusal of
trainer=ddp|fsdp inside a local multirun."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

FIXED = {"model.lora.r": 8, "deliberation.overrides.eps_m": 0.5, "deliberation.overrides.eps_d": 0.5}


def dbfly_train(*args):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("DBFLY_OPTUNA_") and k not in ("SLURM_NTASKS", "LOCAL_RANK", "TORCHELASTIC_RUN_ID")}
    return subprocess.run([sys.executable, "-m", "dbfly.cli.train", "tracking=none", "eval.progress=false", "recipe=plain",
                           "trainer.enable_progress_bar=false", "model.pretrain.enabled=false", *args],
                          capture_output=True, text=True, env=env, timeout=600)


def val_losses(job_dir):
    """{global step: val/loss} as the job's CSV logger wrote them."""
    with open(job_dir / "logs" / "version_0" / "metrics.csv") as f:
        return {int(r["step"]): float(r["val/loss"]) for r in csv.DictReader(f) if r.get("val/loss")}


def test_optuna_search_prunes_a_poor_trial_and_completes_on_val_sr(tiny_bench, tmp_path):
    """Two trials of the optuna_search experiment, their parameters enqueued in the study: lr 5e-3
    learns within its first step, lr 1e-4 does not. The median pruner (after 1 complete trial)
    stops the second at its first validation, where its -val/loss is below the first trial's."""
    logs = tmp_path / "logs"
    logs.mkdir()
    study = optuna.create_study(study_name="dbfly_optuna_search", storage=f"sqlite:///{logs / 'optuna.db'}",
                                direction="maximize")
    for lr in (5e-3, 1e-4):
        study.enqueue_trial({"train.lr": lr, **FIXED})
    r = dbfly_train("experiment=optuna_search", f"data.root={tiny_bench}", f"paths.cache_dir={tmp_path / 'cache'}",
                    f"paths.log_dir={logs}", f"hydra.sweep.dir={tmp_path / 'sweep'}",
                    "hydra.sweeper.n_trials=2", "hydra.sweeper.pruner.n_startup_trials=1",
                    "train.max_train_samples=16", "train.batch_size=4", "+trainer.max_steps=3",
                    "train.val_fraction=0.25", "train.max_val_samples=4", "trainer.log_every_n_steps=1",
                    "eval.max_steps=2", "eval.rerun=none")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    done, pruned = optuna.load_study(study_name="dbfly_optuna_search", storage=f"sqlite:///{logs / 'optuna.db'}").trials
    assert (done.state, pruned.state) == (TrialState.COMPLETE, TrialState.PRUNED)
    assert Path(done.user_attrs["job_dir"]).parent == Path(pruned.user_attrs["job_dir"]).parent == tmp_path / "sweep"
    assert done.params["train.lr"] == 5e-3 and pruned.params["train.lr"] == 1e-4
    # 4 batches an epoch, validation every 0.25 epoch: after global steps 1, 2, 3, each reported as
    # -val/loss (the CSV logger files a mid-epoch validation under the preceding batch's index)
    job = Path(done.user_attrs["job_dir"])
    losses = val_losses(job)
    assert sorted(done.intermediate_values) == [1, 2, 3] and len(losses) == 3
    assert [done.intermediate_values[s] for s in (1, 2, 3)] == pytest.approx([-losses[s] for s in sorted(losses)])
    # the objective: closed-loop SR on the held-out validation episodes of train, from their records
    summary = json.loads((job / "train_summary.json").read_text())
    recs = [json.loads(x) for x in (job / "val_closed_loop" / "records" / "train.jsonl").read_text().splitlines()]
    assert sorted(x["id"] for x in recs) == sorted(summary["data"]["val_episodes"]) and len(recs) == 2
    assert done.value == summary["val_SR"] == pytest.approx(100.0 * sum(x["success"] for x in recs) / len(recs))
    # the pruned trial stopped at its first report, worse than the median (= the one complete trial)
    pjob = Path(pruned.user_attrs["job_dir"])
    assert list(pruned.intermediate_values) == [1]
    assert [pruned.intermediate_values[1]] == pytest.approx([-v for v in val_losses(pjob).values()])
    assert pruned.intermediate_values[1] < done.intermediate_values[1]
    assert not (pjob / "train_summary.json").exists() and not (pjob / "val_closed_loop").exists()
    res = yaml.safe_load((tmp_path / "sweep" / "optuna_results.yaml").read_text())
    assert res["counts"] == {"COMPLETE": 1, "PRUNED": 1} and res["best"]["number"] == done.number


@pytest.mark.parametrize("trainer", ["ddp", "fsdp"])
def test_ddp_and_fsdp_are_refused_in_a_local_multirun(tiny_bench, tmp_path, trainer):
    r = dbfly_train("-m", f"trainer={trainer}", f"data.root={tiny_bench}", f"paths.cache_dir={tmp_path / 'cache'}",
                    f"hydra.sweep.dir={tmp_path / 'sweep'}")
    assert r.returncode != 0
    assert "would re-run the sweep in every rank" in r.stderr + r.stdout
    assert not list(tmp_path.rglob("*.ckpt")) and not (tmp_path / "cache").exists()  # refused before any work

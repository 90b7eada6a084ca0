"""The experiment platform: every study and variant composes; the demo's path (a multirun with
an MLflow parent run and nested job runs, then the report) end to end in the smoke setting."""
import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
EXPERIMENTS = sorted(p.stem for p in (ROOT / "experiments").glob("*.yaml"))
JOBS = sorted(p.stem for p in (CONF / "job").glob("*.yaml"))
VARIANT_FILES = sorted(p.stem for p in (CONF / "variant").glob("*.yaml"))


def compose_train(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train_app", overrides=overrides, return_hydra_config=True)


def study_rows(cfg) -> list[str]:
    """The job names of a study's rows: `hydra.sweeper.rows` (job=... or variant=...), or the
    variants (or jobs) swept as params."""
    sw = cfg.hydra.sweeper
    if sw.get("rows"):
        return [r.split("=", 1)[1] for r in sw.rows]
    params = sw.params
    return str(params["variant"] if "variant" in params else params["job"]).split(",")


def test_studies_are_present():
    assert {"table2_comparison", "table3_ablation", "table4_sampling", "demo", "demo_smoke", "optuna_search"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes(experiment):
    cfg = compose_train([f"experiment={experiment}"])
    assert cfg.study == experiment
    assert cfg.hydra.mode.name == "MULTIRUN"
    if experiment != "optuna_search":
        assert set(study_rows(cfg)) <= set(JOBS) | set(VARIANT_FILES)
        for row in getattr(cfg.hydra.sweeper, "rows", None) or []:  # each row composes, named as its job
            assert compose_train([row]).job_name == row.split("=", 1)[1]
    else:
        assert cfg.hydra.sweeper.metric == "val_SR" and cfg.train.val_closed_loop


@pytest.mark.parametrize("job", JOBS)
def test_every_job_composes(job):
    cfg = compose_train([f"job={job}"])  # job is in the defaults: no plus
    assert cfg.job_name == job
    if job in ("random", "fixed", "expert"):
        assert cfg.policy.name == job
    else:  # the levers of the full variant
        assert cfg.policy.name == "vlm" and cfg.variant.name == "full"
    assert cfg.train.enabled == (job != "zero_shot")
    # the learner's levers differ from the full job in their lever only
    assert cfg.model.pretrain.enabled == (job != "full_random_init")
    rounds = {"full_dagger": 1, "full_conv_dense_grounded_dagger": 1, "full_conv_dense_grounded_dagger2": 2,
              "full_conv_dense_grounded_dagger_teacher": 1, "full_conv_dense_grounded_dagger_wide": 1,
              "full_conv_dense_grounded_dagger_x2": 1, "full_frozen_vision": 1, "full_192px": 1,
              "full_pretrain_x4": 1, "full_pretrain_x8": 1, "full_decimals1": 1,
              "full_decimals1_x2": 1, "full_decimals1_teacher": 1, "full_decimals1_dw10": 1,
              "full_decimals1_tw3": 1, "full_decimals1_dw2p5": 1,
              "full_decimals1_prior50": 1, "full_decimals1_mirror": 1}
    assert cfg.train.dagger_rounds == rounds.get(job, 0)


def test_jobs_are_the_baselines_and_levers_and_variants_are_swept_directly():
    assert set(JOBS) == {"random", "fixed", "expert", "zero_shot", "full_random_init", "full_dagger", "full_lr1e-3",
                         "full_dense_base", "full_conv_dense", "full_conv_dense_lr1e-3", "full_conv_dense_grounded",
                         "full_grounded", "full_conv_dense_target", "full_conv_dense_dense",
                         "full_conv_dense_grounded_dagger", "full_conv_dense_grounded_dagger2",
                         "full_conv_dense_grounded_dagger_teacher", "full_conv_dense_grounded_dagger_wide",
                         "full_conv_dense_grounded_dagger_x2", "full_frozen_vision", "full_192px",
                         "full_pretrain_x4", "full_pretrain_x8", "full_decimals1",
                         "full_decimals1_x2", "full_decimals1_teacher", "full_decimals1_dw10",
                         "full_decimals1_tw3", "full_decimals1_dw2p5",
                         "full_decimals1_prior50", "full_decimals1_mirror"}
    cfg = compose_train(["variant=wo_corr"])
    assert cfg.job_name == "wo_corr" and cfg.policy.name == "vlm" and cfg.train.enabled
    from omegaconf import OmegaConf

    assert "${oc.select:job_name,${variant.name}}" in OmegaConf.to_container(cfg.hydra.sweep)["subdir"]  # run dirs


def test_every_variant_file_is_the_variant_record():
    from omegaconf import OmegaConf

    from dbfly.variants import VARIANTS, variant_from_config

    assert set(VARIANT_FILES) == set(VARIANTS)
    for name in VARIANT_FILES:
        assert variant_from_config(OmegaConf.load(CONF / "variant" / f"{name}.yaml")) == VARIANTS[name]


def test_each_app_has_only_its_own_keys():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        train = compose("train_app")
        evaluate = compose("eval_app")
        data = compose("config")
        bench = compose("bench_app")
    others = {"format", "stats", "preview", "bench", "benchmark"}
    assert not others & set(train) and not others & set(evaluate)
    assert {"format", "stats", "preview", "benchmark"} <= set(data) and "bench" not in data
    assert "bench" in bench and not {"format", "stats", "preview", "benchmark", "train", "model"} & set(bench)
    # model=tiny selects its training config (train=tiny: the paper's with a CPU-sized schedule) and its default
    # recipe (grounded_dagger on the 4x-pretrained base, at lr 1e-3, 1 decimal); recipe=plain is that config alone; other models
    # train by the paper's
    assert train.train.lr == 1.0e-3 and train.recipe_name == "grounded_dagger_x4pre_dec1" and train.train.weight_decay == 0.0
    assert compose_train(["recipe=plain"]).train.lr == 3.0e-3
    assert compose_train(["model=qwen3vl_8b", "model.path=/ckpt"]).train.lr == 1.0e-4


def test_trainers_extend_the_default():
    from omegaconf import OmegaConf

    def trainer(*o):
        return OmegaConf.to_container(compose_train(list(o)).trainer)

    base = {k: v for k, v in trainer().items() if k not in ("accelerator", "precision")}
    for t in ("gpu", "ddp", "fsdp"):
        tr = trainer(f"trainer={t}")
        assert tr["accelerator"] == "gpu" and tr["precision"] == "bf16-mixed"
        assert {k: v for k, v in tr.items() if k in base and k != "devices"} == {k: v for k, v in base.items() if k != "devices"}


def test_rows_sweeper_zips_rows_and_crosses_params():
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from hydra_plugins.dbfly_rows_sweeper import RowsSweeper

    sw = RowsSweeper(rows=["job=random", "variant=wo_vgsd train.lr=0.1"])
    jobs = sw.split_arguments(OverridesParser.create().parse_overrides(["seed=42,1", "eval.max_steps=3"]), None)[0]
    assert jobs == [["job=random", "seed=42", "eval.max_steps=3"], ["job=random", "seed=1", "eval.max_steps=3"],
                    ["variant=wo_vgsd", "train.lr=0.1", "seed=42", "eval.max_steps=3"],
                    ["variant=wo_vgsd", "train.lr=0.1", "seed=1", "eval.max_steps=3"]]
    assert len(sw.split_arguments([], 3)) == 1 and RowsSweeper().split_arguments([], None) == [[[]]]


def test_learner_levers_and_embedded_ablation_studies():
    from dbfly.report.tables import STUDIES

    cfg = compose_train(["experiment=learner_levers"])
    # every lever row but the 4x-train-episodes one, which runs apart on its own benchmark (benchmark=small_wide)
    assert set(study_rows(cfg)) == {k for k, *_ in STUDIES["learner_levers"]} - {"full_conv_dense_grounded_dagger_wide"}
    assert str(cfg.hydra.sweeper.params["seed"]).split(",") == ["42", "1", "2"]
    conv = compose_train(["job=full_conv_dense"])  # the lever reaches the base's settings, the recipe stays
    assert conv.model.size.patch_stem == "conv" and conv.model.size.patch_init == "random"
    assert conv.model.pretrain.dense_weight == 1.0 and conv.variant.name == "full"
    plain = compose_train(["recipe=plain"])
    assert conv.train == plain.train and plain.model.pretrain.dense_weight == 0.0
    grounded = compose_train(["job=full_conv_dense_grounded"])  # its lever is the fine-tuning's grounding terms
    assert dict(grounded.train.grounding) == {"dense_weight": 1.0, "target_weight": 1.0} and grounded.train.lr == 1e-3
    assert grounded.model == compose_train(["job=full_conv_dense_lr1e-3"]).model  # the same base
    # recipe=grounded is that row's recipe as one switch for every variant and baseline of a study
    for overrides in (["variant=full", "recipe=grounded"], ["experiment=embedded_ablation", "recipe=grounded"]):
        rec = compose_train(overrides)
        assert rec.model == grounded.model and rec.train.lr == grounded.train.lr
        assert rec.train.grounding == grounded.train.grounding
    assert compose_train(["variant=wo_corr", "recipe=grounded"]).variant.name == "wo_corr"
    # recipe=grounded_dagger is job=full_conv_dense_grounded_dagger's recipe, likewise
    dag = compose_train(["job=full_conv_dense_grounded_dagger"])
    for overrides in (["variant=wo_smdc", "recipe=grounded_dagger"], ["experiment=embedded_ablation", "recipe=grounded_dagger"]):
        rec = compose_train(overrides)
        assert rec.model == dag.model and rec.recipe_name == "grounded_dagger"
        keys = ("lr", "grounding", "max_epochs", "dagger_rounds", "dagger_episodes", "dagger_states_per_episode",
                "dagger_epochs")
        assert all(rec.train[k] == dag.train[k] for k in keys), [k for k in keys if rec.train[k] != dag.train[k]]
    assert "recipe_name" not in compose_train(["model=qwen3vl_8b"])  # a real checkpoint has no recipe of its own
    for job, terms in (("full_conv_dense_target", (0.0, 1.0)), ("full_conv_dense_dense", (1.0, 0.0))):  # its halves
        half = compose_train([f"job={job}"])
        assert (half.train.grounding.dense_weight, half.train.grounding.target_weight) == terms
        assert half.model == grounded.model and half.train.lr == grounded.train.lr
    assert dict(plain.train.grounding) == {"dense_weight": 0.0, "target_weight": 0.0}  # off without a recipe
    # the DAgger rows: the grounded row with expert passes traded for rounds, three passes in all
    for job, rounds in (("full_conv_dense_grounded_dagger", 1), ("full_conv_dense_grounded_dagger2", 2)):
        dag = compose_train([f"job={job}"])
        assert dag.model == grounded.model and dag.train.grounding == grounded.train.grounding
        assert dag.train.max_epochs + rounds * dag.train.dagger_epochs == grounded.train.max_epochs == 3
        assert dag.train.dagger_states_per_episode is None and dag.train.dagger_episodes == 128
    # the teacher-step row is the one-round row with that switch alone
    from omegaconf import OmegaConf

    a, b = (OmegaConf.to_container(compose_train([f"job={j}"]), resolve=False) for j in
            ("full_conv_dense_grounded_dagger_teacher", "full_conv_dense_grounded_dagger"))
    assert a["train"].pop("dagger_teacher_stop") is True and b["train"].pop("dagger_teacher_stop") is False
    assert a.pop("job_name") == "full_conv_dense_grounded_dagger_teacher" and b.pop("job_name")
    a.pop("hydra", None), b.pop("hydra", None)
    assert a == b
    # the data rows, the 192 px row and the 4x-pretraining row: the one-round row with its train split (4x episodes),
    # its budgets (2x), its view size or its base's pretraining worlds (each in the base's hash: its own base) alone
    one = OmegaConf.to_container(compose_train(["job=full_conv_dense_grounded_dagger"]), resolve=False)
    for job, changed in (("full_conv_dense_grounded_dagger_wide", {("data", "expect_train_episodes"): 1600}),
                         ("full_conv_dense_grounded_dagger_x2", {("train", "max_train_samples"): 16000,
                                                                  ("train", "dagger_episodes"): 256}),
                         ("full_192px", {("model", "image_size"): 192}),
                         ("full_pretrain_x4", {("model", "pretrain", "worlds"): 480}),
                         ("full_pretrain_x8", {("model", "pretrain", "worlds"): 960})):
        row, base = OmegaConf.to_container(compose_train([f"job={job}"]), resolve=False), copy.deepcopy(one)
        for (*groups, key), value in changed.items():
            r, b = row, base
            for g in groups:
                r, b = r[g], b[g]
            assert r.pop(key) == value != b.pop(key), (job, key)
        assert row.pop("job_name") == job and base.pop("job_name") == "full_conv_dense_grounded_dagger"
        row.pop("hydra", None), base.pop("hydra", None)
        assert row == base, job
    # the frozen-tower row is the one-round row with the tower frozen and the dense term (which trains it) off
    row, base = OmegaConf.to_container(compose_train(["job=full_frozen_vision"]), resolve=False), copy.deepcopy(one)
    assert row["model"].pop("freeze_vision") is True and base["model"].pop("freeze_vision") is None
    assert row["train"]["grounding"].pop("dense_weight") == 0.0 and base["train"]["grounding"].pop("dense_weight") == 1.0
    assert row.pop("job_name") == "full_frozen_vision" and base.pop("job_name")
    row.pop("hydra", None), base.pop("hydra", None)
    assert row == base
    # the 1-decimal row is the 4x-pretraining row (the default recipe) with the answers' decimals alone
    row, base = (OmegaConf.to_container(compose_train([f"job={j}"]), resolve=False)
                 for j in ("full_decimals1", "full_pretrain_x4"))
    assert row.pop("decimals") == 1 and base.pop("decimals") == 4
    assert row.pop("job_name") == "full_decimals1" and base.pop("job_name") == "full_pretrain_x4"
    row.pop("hydra", None), base.pop("hydra", None)
    assert row == base
    # its doubled row: the 1-decimal row with the two budgets of the first doubled row, and nothing else
    row, base = (OmegaConf.to_container(compose_train([f"job={j}"]), resolve=False)
                 for j in ("full_decimals1_x2", "full_decimals1"))
    assert (row["train"].pop("max_train_samples"), row["train"].pop("dagger_episodes")) == (16000, 256)
    assert (base["train"].pop("max_train_samples"), base["train"].pop("dagger_episodes")) == (8000, 128)
    assert row.pop("job_name") == "full_decimals1_x2" and base.pop("job_name") == "full_decimals1"
    row.pop("hydra", None), base.pop("hydra", None)
    assert row == base
    # the 1-decimal default with one lever each: the teacher's step after a wrong stop, the decision weight, the target term
    for job, (group, key, value, default) in {"full_decimals1_teacher": ("train", "dagger_teacher_stop", True, False),
                                              "full_decimals1_dw10": ("train", "decision_weight", 10.0, 5.0),
                                              "full_decimals1_tw3": ("train.grounding", "target_weight", 3.0, 1.0),
                                              "full_decimals1_dw2p5": ("train", "decision_weight", 2.5, 5.0),
                                              "full_decimals1_prior50": ("train", "prior_dropout", 0.5, 0.0),
                                              "full_decimals1_mirror": ("train", "mirror", 0.5, 0.0)}.items():
        row, base = (OmegaConf.to_container(compose_train([f"job={j}"]), resolve=False)
                     for j in (job, "full_decimals1"))
        r, b = row, base
        for g in group.split("."):
            r, b = r[g], b[g]
        assert r.pop(key) == value and b.pop(key) == default, job
        assert row.pop("job_name") == job and base.pop("job_name") == "full_decimals1"
        row.pop("hydra", None), base.pop("hydra", None)
        assert row == base, job
    # the committed study file of the ablation under that recipe is the command-line switch, key by key
    from omegaconf import OmegaConf

    study = compose_train(["experiment=embedded_ablation_grounded_dagger"])
    switch = compose_train(["experiment=embedded_ablation", "recipe=grounded_dagger"])
    a, b = (OmegaConf.to_container(c, resolve=False) for c in (study, switch))
    assert a.pop("study") == "embedded_ablation_grounded_dagger" and b.pop("study") == "embedded_ablation"
    a.pop("hydra"), b.pop("hydra")
    assert a == b and study.recipe_name == "grounded_dagger" and study.threads == 1
    assert list(study.hydra.sweeper.rows) == list(switch.hydra.sweeper.rows) and study.hydra.launcher.n_jobs == 2
    # a baseline row trains nothing, so the recipe's DAgger round does not apply to it (dbfly-train refuses
    # rounds without a trained policy); zero-shot still evaluates the recipe's base
    for job in ("random", "fixed", "expert", "zero_shot"):
        base = compose_train([f"job={job}", "recipe=grounded_dagger"])
        assert base.train.dagger_rounds == 0 and base.recipe_name == "grounded_dagger", job
    assert compose_train(["job=zero_shot", "recipe=grounded_dagger"]).model == grounded.model
    cfg = compose_train(["experiment=embedded_ablation"])
    jobs = set(study_rows(cfg))
    variants = {"full", "wo_vgsd", "wo_smdc", "wo_corr", "wo_stop", "wo_s", "wo_cv", "wo_cvs"}
    assert variants | {"random", "fixed", "zero_shot", "traveluav_style", "dg3vln_style"} == jobs
    assert len(str(cfg.hydra.sweeper.params["seed"]).split(",")) >= 2
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        bench = compose(config_name="config", overrides=["benchmark=embedded"]).benchmark
    assert all(bench.splits[s] >= 150 for s in ("test", "unobject", "unscene")) and bench.splits.train == 400


def test_paper_studies_cover_the_paper_rows():
    from dbfly.report.tables import STUDIES

    for study in ("table2_comparison", "table3_ablation", "table4_sampling"):
        cfg = compose_train([f"experiment={study}"])
        ours = set(study_rows(cfg))
        assert ours == {k for k, *_ in STUDIES[study] if k is not None}


def test_model_and_trainer_groups_compose():
    cfg = compose_train(["model=qwen3vl_8b", "model.path=/ckpt", "trainer=fsdp"])
    assert cfg.model.finetune == "lora" and cfg.model.lora.r == 8 and cfg.model.lora.alpha == 16
    assert cfg.train.lr == 1e-4 and cfg.train.accumulate_grad_batches == 16 and cfg.train.batch_size == 1
    assert cfg.train.max_epochs == 2 and cfg.train.warmup_ratio == 0.1
    assert cfg.train.decision_weight == 1.0  # the paper's plain eq. 13 loss
    assert compose_train([]).train.decision_weight == 5.0  # the tiny model's decision-weighted loss
    assert cfg.trainer.precision == "bf16-mixed" and "FSDP" in cfg.trainer.strategy._target_
    assert compose_train(["trainer=ddp"]).trainer.strategy == "ddp"


def test_demo_smoke_sweep_tracks_and_reports(tiny_bench, tmp_path):
    sweep, logs = tmp_path / "sweep", tmp_path / "logs"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "experiment=demo_smoke", f"data.root={tiny_bench}",
                        f"paths.log_dir={logs}", f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    from dbfly.tracking.mlflow_log import read_sweep, tracking_uri

    parent = (sweep / "mlflow_parent_run_id").read_text().strip()
    df = read_sweep(tracking_uri(None, logs), parent)
    assert sorted(df["run_name"]) == ["fixed", "full", "random", "wo_vgsd"]
    assert set(df["status"]) == {"FINISHED"}
    jobs = {json.loads((d / "config.json").read_text())["job_name"]: d for d in sweep.iterdir() if (d / "config.json").exists()}
    for name, d in jobs.items():
        recs = [json.loads(x) for x in (d / "records" / "test.jsonl").read_text().splitlines()]
        sr = 100.0 * sum(x["success"] for x in recs) / len(recs)
        assert float(df.loc[df["run_name"] == name, "metrics.test/SR"].iloc[0]) == pytest.approx(sr)
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.report", f"report.sweep_dir={sweep}", f"report.out_dir={tmp_path / 'rep'}",
                        f"paths.log_dir={logs}", f"report.parent_run={parent}", f"hydra.run.dir={tmp_path / 'r'}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    md = (tmp_path / "rep" / "table3_ablation" / "table3_ablation.md").read_text()
    tex = (tmp_path / "rep" / "table3_ablation" / "table3_ablation.tex").read_text()
    assert "\\toprule" in tex and "\\multicolumn" in tex
    # the DBFly row's Test NE equals the mean final distance of the full job's records (cap 500 m)
    recs = [json.loads(x) for x in (jobs["full"] / "records" / "test.jsonl").read_text().splitlines()]
    d = [x["final_distance"] for x in recs if x["final_distance"] <= 500]
    def cells(label):  # Method, Seeds, then Test SR, OSR, NE, SPL, ...
        row = next(line for line in md.splitlines() if line.startswith(f"| {label} |"))
        return [c.strip() for c in row.strip().strip("|").split("|")]
    ours, paper = cells("DBFly (ours)"), cells("DBFly (paper)")
    assert ours[1] == "1" and float(ours[4]) == pytest.approx(sum(d) / len(d), abs=0.05)  # one decimal
    assert paper[4] == "16.83"  # the paper's Test NE, its own row
    page = (tmp_path / "rep" / "table3_ablation" / "index.html").read_text()  # the jobs' MLflow runs, from the parent's tags
    assert parent in page and all(df.loc[df["run_name"] == n, "run_id"].iloc[0] in page for n in ("full", "wo_vgsd"))
    assert (tmp_path / "rep" / "table3_ablation" / "sr_spl.png").stat().st_size > 1000
    # the report is logged to the parent run
    from mlflow import MlflowClient

    arts = [a.path for a in MlflowClient(tracking_uri(None, logs)).list_artifacts(parent, "report")]
    assert any("table3_ablation" in a for a in arts)


def _config_dict(cfg) -> dict:
    from omegaconf import OmegaConf

    c = OmegaConf.to_container(cfg, resolve=False)
    c.pop("hydra", None)
    return c


def test_the_tiny_default_is_the_measured_dagger_row():
    """The tiny model's default recipe is job=full_decimals1's settings, key by key (the row measured over 3 seeds
    in reports/benchmarks/issue12_learner.md), whichever way it is asked for; recipe=grounded_dagger_x4pre is the
    same at 4 decimals (job=full_pretrain_x4), and recipe=grounded_dagger that on the 120-world base
    (job=full_conv_dense_grounded_dagger)."""
    default, row = _config_dict(compose_train([])), _config_dict(compose_train(["job=full_decimals1"]))
    assert default.pop("recipe_name") == "grounded_dagger_x4pre_dec1" and row.pop("recipe_name") == "plain"
    assert default.pop("job_name") == "${variant.name}" and row.pop("job_name") == "full_decimals1"
    assert default.pop("recipe_model") == "tiny" and "recipe_model" not in row  # dbfly-train refuses it for a real model
    assert default == row
    assert compose_train([]).hydra.runtime.choices.recipe == "tiny"  # selected by the model's name
    explicit = _config_dict(compose_train(["recipe=grounded_dagger_x4pre_dec1"]))
    assert explicit == {**default, "recipe_name": "grounded_dagger_x4pre_dec1", "job_name": "${variant.name}",
                        "recipe_model": "tiny"}
    four = _config_dict(compose_train(["recipe=grounded_dagger_x4pre"]))
    assert four.pop("decimals") == 4 and default.pop("decimals") == 1
    assert {**four, "recipe_name": None} == {**default, "recipe_name": None, "recipe_model": "tiny",
                                             "job_name": "${variant.name}"}
    older = _config_dict(compose_train(["recipe=grounded_dagger"]))
    assert older.pop("decimals") == 4
    assert older["model"]["pretrain"].pop("worlds") == 120 and default["model"]["pretrain"].pop("worlds") == 480
    assert {**older, "recipe_name": None} == {**default, "recipe_name": None, "recipe_model": "tiny",
                                              "job_name": "${variant.name}"}
    # the conv + dense base, the grounding terms, one DAgger round in three passes
    cfg = compose_train(["variant=wo_cvs"])
    assert (cfg.model.size.patch_stem, cfg.model.pretrain.dense_weight, cfg.train.lr) == ("conv", 1.0, 1e-3)
    assert (cfg.train.max_epochs, cfg.train.dagger_rounds, cfg.train.dagger_epochs) == (2, 1, 1)
    assert cfg.variant.name == "wo_cvs"  # every row of a study the same way


def test_recipe_plain_is_the_tiny_training_config_alone():
    """recipe=plain: conf/train/tiny.yaml's recipe on the linear-patch base, nothing of grounded_dagger (the
    values written in that file and in conf/model/tiny.yaml, read independently here)."""
    from omegaconf import OmegaConf

    tiny_train, tiny_model = OmegaConf.load(CONF / "train" / "tiny.yaml"), OmegaConf.load(CONF / "model" / "tiny.yaml")
    plain = compose_train(["recipe=plain"])
    assert plain.recipe_name == "plain"
    for key in ("lr", "batch_size", "max_epochs", "max_train_samples", "decision_weight"):
        assert plain.train[key] == tiny_train[key], key
    assert plain.train.dagger_rounds == 0 and plain.train.grounding.dense_weight == plain.train.grounding.target_weight == 0
    assert OmegaConf.to_container(plain.model.size) == OmegaConf.to_container(tiny_model.size)  # no patch stem
    assert plain.model.pretrain.dense_weight == tiny_model.pretrain.dense_weight == 0.0
    # a real checkpoint: no recipe of its own, the paper's training config
    real = compose_train(["model=qwen3vl_8b"])
    assert "recipe_name" not in real and real.train.dagger_rounds == 0 and real.train.lr == 1e-4


@pytest.mark.parametrize("job", [j for j in JOBS if j.startswith("full_")])
def test_each_lever_keeps_the_recipe_it_was_measured_under(job):
    """Every lever job was measured against recipe=plain (the default until 2026-12-17): it pins it, so a
    lever row means what its report says whatever the default is. A baseline row follows the study's recipe."""
    assert compose_train([f"job={job}"]).recipe_name == "plain"


def test_baselines_follow_the_rows_recipe_and_studies_pin_theirs():
    for job in ("random", "fixed", "expert", "zero_shot"):
        assert compose_train([f"job={job}"]).recipe_name == "grounded_dagger_x4pre_dec1"
        assert compose_train([f"job={job}", "recipe=plain"]).recipe_name == "plain"
    assert compose_train(["experiment=embedded_ablation"]).recipe_name == "grounded_dagger_x4pre_dec1"  # the default
    levers = compose_train(["experiment=learner_levers"])
    assert levers.recipe_name == "plain" and levers.train.lr == 3e-3  # its variant=full row: the old default
    assert compose_train(["experiment=learner_levers", "recipe=grounded_dagger"]).recipe_name == "grounded_dagger"


def test_make_demo_builds_the_base_of_the_demos_recipe():
    """The Makefile's pretrain step builds the base up front so the parallel jobs find it: it must be the base of
    the recipe experiments/demo.yaml pins (else every trained row would build its own, racing)."""
    import re

    make = (ROOT / "Makefile").read_text()
    recipe = re.search(r"^DEMO_RECIPE \?= (\S+)$", make, re.M).group(1)
    assert "dbfly-train pretrain recipe=$(DEMO_RECIPE)" in make
    demo = compose_train(["experiment=demo"])
    assert demo.recipe_name == recipe == "plain"
    pre = compose_train([f"recipe={recipe}"])
    assert demo.model == pre.model  # the same base settings, so the same cached base (its hash)


def test_the_grounded_recipe_is_refused_for_a_real_model():
    """recipe=grounded changes the tiny model's patch stem and pretraining: a real checkpoint has neither."""
    from dbfly.cli.train import check_train_config

    for recipe in ("grounded", "grounded_dagger"):
        cfg = compose_train(["model=qwen3vl_8b", f"recipe={recipe}"])
        with pytest.raises(SystemExit, match=f"recipe={recipe} is the tiny model's embedded recipe.*model=qwen3vl_8b"):
            check_train_config(cfg)
        check_train_config(compose_train([f"recipe={recipe}"]))  # the tiny model it is for passes


def test_a_baseline_row_runs_under_the_dagger_recipe(tiny_bench, tmp_path):
    """Regression: under recipe=grounded_dagger the baseline rows of experiment=embedded_ablation stopped the
    sweep ("train.dagger_rounds needs a trained VLM policy"): a scripted baseline trains nothing."""
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "job=random", "recipe=grounded_dagger",
                        f"data.root={tiny_bench}", "tracking=none", f"paths.cache_dir={tmp_path / 'cache'}",
                        "eval.max_steps=3", "train.eval_splits=test", "threads=1", "eval.progress=false",
                        f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "train_summary.json").read_text())
    assert summary["job"] == "random" and "test" in json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").glob("tiny-qwen3vl-*"))  # no base built


def _compose_app(app, overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(app, overrides=overrides)


@pytest.mark.parametrize("app", ["eval_app", "serve_app"])
def test_a_bare_tiny_model_is_the_default_recipes_base_in_every_app(app):
    """dbfly-eval / dbfly-serve policy=vlm model=tiny without model.path build the base that dbfly-train's default
    fine-tunes and its zero-shot row flies: the same model settings (so the same cached base), recipe=plain the
    linear-patch one, and a real checkpoint none."""
    for overrides in ([], ["recipe=plain"]):
        assert _compose_app(app, overrides).model == compose_train(overrides).model, overrides
    assert _compose_app(app, []).model.size.patch_stem == "conv"
    assert "patch_stem" not in _compose_app(app, ["recipe=plain"]).model.size
    assert "recipe_name" not in _compose_app(app, ["model=qwen3vl_8b"])


def test_the_embedded_recipe_is_refused_for_a_real_model_by_eval_and_serve(tmp_path):
    """A recipe names its model: dbfly-eval and dbfly-serve refuse recipe=grounded for a real checkpoint by name,
    before any model loads (the path does not exist)."""
    for prog in ("eval", "serve"):
        r = subprocess.run([sys.executable, "-m", f"dbfly.cli.{prog}", "policy=vlm", "model=qwen3vl_8b",
                            f"model.path={tmp_path / 'absent'}", "recipe=grounded", f"hydra.run.dir={tmp_path / prog}"]
                           + (["tracking=none"] if prog == "eval" else []), capture_output=True, text=True, timeout=120)
        assert r.returncode != 0
        assert f"dbfly-{prog}: recipe=grounded is the tiny model's embedded recipe" in r.stderr + r.stdout, r.stderr[-2000:]

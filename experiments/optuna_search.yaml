# @package _global_
# Optuna search (in-repo sweeper on Optuna's ask-and-tell API, resumable SQLite storage) over the
# learning rate, the LoRA rank and two label thresholds, maximising closed-loop SR on the held-out
# validation episodes of train (val_SR); poor trials can be pruned by the median pruner.
# Trials are jobs of the sweep: each is an MLflow run under the study's parent run.
# Run: dbfly-train experiment=optuna_search [hydra.sweeper.n_trials=20]
defaults:
  - override /hydra/sweeper: dbfly_optuna
study: optuna_search
job_name: optuna_trial
train:
  val_closed_loop: true
  eval_after: false
trainer:
  val_check_interval: 0.25  # intermediate values for the pruner
hydra:
  mode: MULTIRUN
  sweeper:
    study_name: dbfly_optuna_search
    storage: sqlite:///${paths.log_dir}/optuna.db
    direction: maximize
    metric: val_SR
    n_trials: 12
    n_jobs: 1
    seed: 0
    pruner: {name: median, n_startup_trials: 4, n_warmup_steps: 0, interval_steps: 1}
    params:
      train.lr: "float(1e-4, 5e-3, log=true)"
      model.lora.r: "choice(4, 8, 16)"
      +deliberation.overrides.eps_m: "float(0.3, 0.7)"
      +deliberation.overrides.eps_d: "float(0.3, 0.7)"

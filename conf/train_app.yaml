# dbfly-train: train a variant (or evaluate a baseline job), then evaluate it closed-loop.
defaults:
  - base
  - policy: vlm
  - train: paper
  - trainer: cpu
  - model: tiny
  - tracking: mlflow
  - _self_
  # the model's default recipe, conf/recipe/<model>.yaml where it exists (tiny: grounded_dagger_x4pre_dec1; a real checkpoint
  # has none); recipe=NAME picks another for every row of a study, recipe=plain the model's training config alone
  - optional recipe: ${model}
  - job: null  # a baseline or a lever of the full variant (conf/job); a variant row is variant=NAME
  - experiment: null  # a named study from experiments/ (conf/experiment links there)

job_name: ${variant.name}  # the run's name (MLflow, run dir, report row); conf/job/* name their own

hydra:
  callbacks:
    mlflow_sweep:  # the sweep's parent MLflow run, created before its jobs start
      _target_: dbfly.tracking.jobs.SweepCallback

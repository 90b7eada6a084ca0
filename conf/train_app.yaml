# dbfly-train: train a variant (or evaluate a baseline job), then evaluate it closed-loop.
defaults:
  - base
  - policy: vlm
  - train: paper
  - trainer: cpu
  - model: tiny
  - tracking: mlflow
  - _self_
  - recipe: null  # recipe=grounded: the embedded learner's best measured recipe for every row (conf/recipe)
  - job: null  # a baseline or a lever of the full variant (conf/job); a variant row is variant=NAME
  - experiment: null  # a named study from experiments/ (conf/experiment links there)

job_name: ${variant.name}  # the run's name (MLflow, run dir, report row); conf/job/* name their own

hydra:
  callbacks:
    mlflow_sweep:  # the sweep's parent MLflow run, created before its jobs start
      _target_: dbfly.tracking.jobs.SweepCallback

# dbfly-train: train a variant (or evaluate a baseline job), then evaluate it closed-loop.
defaults:
  - base
  - policy: vlm
  - train: paper
  - trainer: cpu
  - model: tiny
  - tracking: mlflow
  - _self_
  - experiment: null  # a named study from experiments/ (conf/experiment links there)

hydra:
  callbacks:
    mlflow_sweep:  # the sweep's parent MLflow run, created before its jobs start
      _target_: dbfly.tracking.jobs.SweepCallback

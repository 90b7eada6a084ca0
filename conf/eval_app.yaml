# dbfly-eval: a policy (a baseline, or policy=vlm with model=...) on the evaluation splits.
defaults:
  - base
  - policy: expert
  - train: null  # model=tiny names its training recipe; dbfly-eval reads none of it
  - model: tiny  # used by policy=vlm (model.path=<checkpoint> for a real one)
  - tracking: mlflow  # one MLflow run per evaluation, as dbfly-train's jobs (tracking=none: off)
  - _self_

data:
  split: all  # test, unobject and unscene

hydra:
  callbacks:
    mlflow_sweep:  # a multirun's parent MLflow run, as in dbfly-train
      _target_: dbfly.tracking.jobs.SweepCallback

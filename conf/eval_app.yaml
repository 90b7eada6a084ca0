# dbfly-eval: a policy (a baseline, or policy=vlm with model=...) on the evaluation splits.
defaults:
  - base
  - policy: expert
  - train: null  # model=tiny names its training recipe; dbfly-eval reads none of it
  - model: tiny  # used by policy=vlm (model.path=<checkpoint> for a real one)
  # the model's default recipe, as in dbfly-train (conf/recipe/<model>.yaml where it exists): a bare model=tiny
  # is the base that dbfly-train's default fine-tunes and its zero-shot row flies; recipe=plain the linear-patch one
  - optional recipe: ${model}
  - tracking: mlflow  # one MLflow run per evaluation, as dbfly-train's jobs (tracking=none: off)
  - _self_

data:
  split: all  # test, unobject and unscene

hydra:
  callbacks:
    mlflow_sweep:  # a multirun's parent MLflow run, as in dbfly-train
      _target_: dbfly.tracking.jobs.SweepCallback
  # dbfly-eval reevaluate +run=RUN: named after the job (RUN's directory name), not the app's defaults
  run:
    dir: ${paths.output_dir}/${hydra:job.name}/${command}/${now:%Y-%m-%d_%H-%M-%S}_${dbfly_run_name:${oc.select:run,''},${oc.select:job_name,${variant.name}}_seed${seed}}
  sweep:
    subdir: ${hydra:job.num}_${dbfly_run_name:${oc.select:run,''},${oc.select:job_name,${variant.name}}_seed${seed}}

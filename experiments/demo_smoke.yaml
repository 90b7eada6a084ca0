# @package _global_
# The demo's path in under two minutes (tests): two baselines and two variants, a few steps.
defaults:
  - demo
study: demo_smoke
train:
  max_train_samples: 16
  batch_size: 4
  eval_splits: test
eval:
  max_steps: 3
  rerun: first:1
trainer:
  max_steps: 4
model:
  pretrain:  # a few worlds: the smoke path builds (and locks) a base of its own
    worlds: 2
    poses_per_world: 5
    questions_per_view: 2
    heldout_worlds: 1
    heldout_questions: 8
    epochs: 1
    batch_size: 4
hydra:
  sweeper:
    rows: [job=random, job=fixed, variant=full, variant=wo_vgsd]

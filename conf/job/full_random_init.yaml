# @package _global_
# The full variant fine-tuned from the random-init tiny model (no pretraining stage): the
# pretraining lever's control.
defaults:
  - override /variant: full
  - override /recipe: plain  # a lever measured against recipe=plain (the default until 2026-12-17)
model:
  pretrain:
    enabled: false
job_name: full_random_init

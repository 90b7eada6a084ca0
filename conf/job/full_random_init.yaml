# @package _global_
# The full variant fine-tuned from the random-init tiny model (no pretraining stage): the
# pretraining lever's control.
defaults:
  - override /variant: full
model:
  pretrain:
    enabled: false
job_name: full_random_init

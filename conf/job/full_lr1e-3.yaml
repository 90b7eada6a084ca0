# @package _global_
# The full variant fine-tuned at lr 1e-3 instead of the tiny recipe's 3e-3 (issue 12): the vision
# probe learns local colour in 3 of 3 seeds at 1e-3 and 0-1 of 3 at 3e-3.
defaults:
  - override /variant: full
  - override /recipe: plain  # a lever measured against recipe=plain (the default until 2026-12-17)
train:
  lr: 1.0e-3
job_name: full_lr1e-3

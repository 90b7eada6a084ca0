# @package _global_
# Baseline job: closed-loop evaluation of the random policy (nothing to train).
defaults:
  - override /policy: random
job_name: random
train:
  dagger_rounds: 0  # nothing is trained here, so a recipe's DAgger rounds (recipe=grounded_dagger) do not apply

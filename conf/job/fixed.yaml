# @package _global_
# Baseline job: closed-loop evaluation of the fixed policy (nothing to train).
defaults:
  - override /policy: fixed
job_name: fixed
train:
  dagger_rounds: 0  # nothing is trained here, so a recipe's DAgger rounds (recipe=grounded_dagger) do not apply

# @package _global_
# Baseline job: closed-loop evaluation of the expert policy (nothing to train).
defaults:
  - override /policy: expert
job_name: expert
train:
  dagger_rounds: 0  # nothing is trained here, so a recipe's DAgger rounds (recipe=grounded_dagger) do not apply

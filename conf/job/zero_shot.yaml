# @package _global_
# The base model with the full variant's prompt, no fine-tuning (the paper's zero-shot rows).
defaults:
  - override /variant: full
train:
  enabled: false
  dagger_rounds: 0  # nothing is trained here, so a recipe's DAgger rounds (recipe=grounded_dagger) do not apply
job_name: zero_shot

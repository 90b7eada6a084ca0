# @package _global_
# The base model with the full variant's prompt, no fine-tuning (the paper's zero-shot rows).
defaults:
  - override /variant: full
train:
  enabled: false
job_name: zero_shot

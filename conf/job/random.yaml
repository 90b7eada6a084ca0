# @package _global_
# Baseline job: closed-loop evaluation of the random policy (nothing to train).
defaults:
  - override /policy: random
job_name: random

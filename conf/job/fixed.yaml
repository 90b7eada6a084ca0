# @package _global_
# Baseline job: closed-loop evaluation of the fixed policy (nothing to train).
defaults:
  - override /policy: fixed
job_name: fixed

# @package _global_
# Baseline job: closed-loop evaluation of the expert policy (nothing to train).
defaults:
  - override /policy: expert
job_name: expert

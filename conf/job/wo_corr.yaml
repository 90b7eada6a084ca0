# @package _global_
# Train the wo_corr variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_corr
job_name: wo_corr

# @package _global_
# Train the wo_cv variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_cv
job_name: wo_cv

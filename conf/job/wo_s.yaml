# @package _global_
# Train the wo_s variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_s
job_name: wo_s

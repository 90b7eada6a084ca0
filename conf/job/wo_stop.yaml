# @package _global_
# Train the wo_stop variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_stop
job_name: wo_stop

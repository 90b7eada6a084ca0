# @package _global_
# Train the wo_smdc variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_smdc
job_name: wo_smdc

# @package _global_
# Train the wo_vgsd variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_vgsd
job_name: wo_vgsd

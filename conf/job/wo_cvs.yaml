# @package _global_
# Train the wo_cvs variant, then evaluate it closed-loop.
defaults:
  - override /variant: wo_cvs
job_name: wo_cvs

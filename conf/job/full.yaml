# @package _global_
# Train the full variant, then evaluate it closed-loop.
defaults:
  - override /variant: full
job_name: full

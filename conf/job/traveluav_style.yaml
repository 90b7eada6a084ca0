# @package _global_
# Train the traveluav_style variant, then evaluate it closed-loop.
defaults:
  - override /variant: traveluav_style
job_name: traveluav_style

# @package _global_
# Train the dg3vln_style variant, then evaluate it closed-loop.
defaults:
  - override /variant: dg3vln_style
job_name: dg3vln_style

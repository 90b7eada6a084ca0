# @package _global_
# job=full_conv_dense_grounded with the target term only (train.grounding.dense_weight=0; issue 12).
# Hypothesis, written before the run: the grounding row's gain is in the stop (more stops, each Test
# success a stop within 10 m), which the target term's "where / whether the target is in view" feeds;
# the target term alone keeps most of the +6 pp. If not, the dense term's kept grounding is needed.
defaults:
  - full_conv_dense_grounded
train:
  grounding:
    dense_weight: 0.0
    target_weight: 1.0
job_name: full_conv_dense_target

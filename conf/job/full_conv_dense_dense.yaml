# @package _global_
# job=full_conv_dense_grounded with the dense term only (train.grounding.target_weight=0; issue 12):
# the other half of the decomposition of job=full_conv_dense_target. Hypothesis, written before the
# run: the dense term alone keeps the tokens' grounding but gives the decisions no instruction-
# conditional signal, so it stays near job=full_conv_dense_lr1e-3.
defaults:
  - full_conv_dense_grounded
train:
  grounding:
    dense_weight: 1.0
    target_weight: 0.0
job_name: full_conv_dense_dense

# @package _global_
# job=full_conv_dense_lr1e-3 with the grounding terms during fine-tuning (train.grounding; issue 12).
# Hypothesis, written before the run: at lr 1e-3 the conv + dense base's views start to reach the
# decisions (direction right in 8-11 % of the states where the prompt's prior is wrong), too weakly
# to move SR. A dense term on the train views keeps the tokens' grounding, and a target term at the
# prompt's last position teaches the instruction-conditional lookup that the direction and the stop
# need, on every state, not only where the prior is wrong. Departs from eq. 13; off in the paper recipe.
defaults:
  - full_conv_dense_lr1e-3
train:
  grounding:
    dense_weight: 1.0
    target_weight: 1.0
job_name: full_conv_dense_grounded

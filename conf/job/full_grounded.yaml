# @package _global_
# The recipe=plain pretrained base (linear patch embedding, no dense pretraining) fine-tuned at lr 1e-3 with
# the grounding terms (train.grounding; issue 12). Hypothesis, written before the run: if the terms in
# fine-tuning carry the effect of job=full_conv_dense_grounded, this row matches it without the conv
# stem and the dense base; if the base's grounding is needed, it stays at job=full_lr1e-3's level.
defaults:
  - full_lr1e-3
train:
  grounding:
    dense_weight: 1.0
    target_weight: 1.0
job_name: full_grounded

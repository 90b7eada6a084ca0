# @package _global_
# The full variant fine-tuned from a base pretrained with the dense grounding loss beside the
# answers (model.pretrain.dense_weight: each visual token's object category and colour, from the
# render masks; issue 12). The base is its own hash, built once; fine-tuning is recipe=plain.
defaults:
  - override /variant: full
  - override /recipe: plain  # a lever measured against recipe=plain (the default until 2026-12-17)
model:
  pretrain:
    dense_weight: 1.0
job_name: full_dense_base

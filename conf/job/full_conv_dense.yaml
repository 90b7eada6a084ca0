# @package _global_
# The full variant fine-tuned from a base with the conv patch stem (dbfly.model.patch_stem) and
# pretrained with the dense grounding loss (model.pretrain.dense_weight) (issue 12). Together they
# let the vision probe learn 4-12 px squares on scene backgrounds, which neither does alone.
# The base is its own hash, built once; fine-tuning is recipe=plain.
defaults:
  - override /variant: full
  - override /recipe: plain  # a lever measured against recipe=plain (the default until 2026-12-17)
model:
  size:
    patch_stem: conv
    patch_init: random  # the low-pass init belongs to the linear embedding
  pretrain:
    dense_weight: 1.0
job_name: full_conv_dense

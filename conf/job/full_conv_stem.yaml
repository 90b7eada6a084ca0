# @package _global_
# The full variant from a base whose patch embedding is the conv stem (dbfly.model.patch_stem:
# colour detectors on 2x2 cells, max- and mean-pooled over each patch) instead of Qwen3-VL's linear
# one (issue 12). The base is pretrained by the same recipe (its own hash, built once).
defaults:
  - override /variant: full
model:
  size:
    patch_stem: conv
    patch_init: random  # the low-pass init belongs to the linear embedding
job_name: full_conv_stem

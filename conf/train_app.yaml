# dbfly-train: train a variant, then evaluate it closed-loop on the test splits.
defaults:
  - config
  - train: paper
  - trainer: cpu
  - model: tiny
  - override policy: vlm
  - _self_

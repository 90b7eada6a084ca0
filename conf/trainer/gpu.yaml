# One GPU, bf16 mixed precision.
defaults:
  - default
  - _self_
accelerator: gpu
precision: bf16-mixed

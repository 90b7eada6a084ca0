# One CPU process, full precision.
defaults:
  - default
  - _self_
accelerator: cpu
precision: 32-true

# Root config of dbfly-data and dbfly-bench (base + a default policy for dbfly-eval).
defaults:
  - base
  - policy: expert
  - _self_

# dbfly-eval: the root config with the evaluation splits by default.
defaults:
  - config
  - _self_

data:
  split: all  # test, unobject and unscene

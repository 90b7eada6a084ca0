# dbfly-eval: the root config with the evaluation splits by default.
defaults:
  - config
  - model: tiny  # used by policy=vlm (model.path=<checkpoint> for a real one)
  - _self_

data:
  split: all  # test, unobject and unscene

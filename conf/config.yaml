# dbfly-data: generate the procedural benchmark (benchmark=...), label statistics, contact sheets, export.
defaults:
  - base
  - benchmark: small
  - _self_

format: llamafactory  # export format
stats:
  splits: present  # every split directory under data.root; or all (test, unobject, unscene), or a comma list (data.split on the command line wins)
preview:
  split: train
  episode: 0  # index in the split, or an episode id
  frames: 8  # frames along the expert path on the contact sheet
  size: 128

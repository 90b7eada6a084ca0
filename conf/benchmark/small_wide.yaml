# The small benchmark with four times the train episodes (issue 12's "more train episodes" lever):
# the same seed, scenes and test splits (an episode is deterministic in (seed, split, index), and each
# split's priors are drawn from its own size), 1,600 train episodes instead of 400. Train split only
# grows: job=full_conv_dense_grounded_dagger_wide is measured on it against the small benchmark's row.
defaults:
  - small
  - _self_
name: small_wide
splits: {train: 1600, test: 50, unobject: 50, unscene: 50}

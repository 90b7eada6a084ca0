# @package _global_
# recipe=grounded with one DAgger round in the same three passes (issue 12; tiny model only), one switch for
# every row of a study (variants and baselines alike: each trained row relabels its own flights with its own
# label builder, so an ablation stays an ablation):
#   dbfly-train variant=wo_smdc recipe=grounded_dagger    dbfly-train experiment=embedded_ablation recipe=grounded_dagger
# Measured as job=full_conv_dense_grounded_dagger over 3 seeds: +4.0 pp overall SR pooled against
# recipe=grounded (p 0.033), +10.9 pp against the default (p 2e-8); the direction is read from the views
# where the prompt's prior is wrong in 19-39 % of Test decisions, against 4-6 % without DAgger
# (reports/benchmarks/issue12_learner.md). Departs from the paper three times (the stem, the auxiliary terms,
# DAgger); it is the tiny model's default recipe since 2026-12-17 (conf/recipe/tiny.yaml), never a real model's.
defaults:
  - grounded
  - _self_
recipe_name: grounded_dagger
train:
  max_epochs: 2
  dagger_rounds: 1
  dagger_episodes: 128
  dagger_states_per_episode: null
  dagger_epochs: 1

# @package _global_
# The tiny model's default recipe (train_app.yaml selects recipe=<model> when that file exists; a real
# checkpoint has none): recipe=grounded_dagger, the embedded learner's best measured recipe (issue 12).
# Issue 12 asks the tiny default to use DAgger where it helps, and every other lever decided by measurement
# over seeds: under the issue-14 protocol this recipe reaches Test SR 14.7 +- 7.6 % over 3 seeds against
# 4.0 +- 0 % for recipe=plain (+10.9 pp [+7.3, +14.9] overall, p 2e-8; reports/benchmarks/issue12_learner.md).
# Every row of a study (variants and baselines) gets it alike, so an ablation stays an ablation.
# recipe=plain: the CPU-sized paper recipe without the stem, the grounding terms and DAgger (the old default).
defaults:
  - grounded_dagger
  - _self_

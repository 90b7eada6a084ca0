# @package _global_
# recipe=grounded_dagger on a base pretrained on 4x the worlds (480 instead of 120, each seen twice: 4x the
# pretraining steps, ~34 min to build once on a slow 2-core machine, against ~9), one switch for every row of a
# study (tiny model only; variants and baselines alike, the zero-shot row evaluates that base):
#   dbfly-train variant=wo_smdc recipe=grounded_dagger_x4pre
# Measured as job=full_pretrain_x4 over 3 seeds against recipe=grounded_dagger (reports/benchmarks/issue12_learner.md,
# thirteenth session). The fine-tuning itself is grounded_dagger's, step for step: only the base differs.
defaults:
  - grounded_dagger
  - _self_
recipe_name: grounded_dagger_x4pre
model:
  pretrain:
    worlds: 480

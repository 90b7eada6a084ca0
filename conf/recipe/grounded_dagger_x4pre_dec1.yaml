# @package _global_
# recipe=grounded_dagger_x4pre with the answers' waypoints printed to 1 decimal (0.1 m) instead of the paper's 4:
# the targets, DAgger's relabelled answers and the grammar of constrained decoding alike (the top-level `decimals`;
# the base is grounded_dagger_x4pre's, whose hash does not read it). One switch for every row of a study (tiny
# model only; variants and baselines alike):
#   dbfly-train variant=wo_smdc recipe=grounded_dagger_x4pre_dec1
# Measured as job=full_decimals1 over 3 seeds against recipe=grounded_dagger_x4pre (fifteenth session,
# reports/benchmarks/issue12_learner.md): overall SR +5.1 pp [+1.1, +9.1] pooled (p 0.025), Test SR 22 / 22 / 24 %.
# The three digits it drops (mm and below) cannot be read from 128 px views: they were ~13 of the answer's ~69
# tokens of noise in the cross-entropy. A fourth departure from the paper (its example answer prints 4 decimals).
defaults:
  - grounded_dagger_x4pre
  - _self_
recipe_name: grounded_dagger_x4pre_dec1
decimals: 1

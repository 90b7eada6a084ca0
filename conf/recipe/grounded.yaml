# @package _global_
# The embedded learner's best measured recipe (issue 12; tiny model only), one switch for every row of a
# study (variants and baselines alike, so an ablation stays an ablation):
#   dbfly-train variant=wo_corr recipe=grounded      dbfly-train experiment=embedded_ablation recipe=grounded
# The base with the conv patch stem and dense grounding in pretraining (its own hash, built once), fine-tuned
# at lr 1e-3 with both grounding terms beside eq. 13. Measured as job=full_conv_dense_grounded over 3 seeds:
# +6.9 pp overall SR pooled against the default, p 0.0002 (reports/benchmarks/issue12_learner.md). Departs
# from the paper twice (the stem, the auxiliary terms), so it is not the default.
recipe_name: grounded
recipe_model: tiny  # dbfly-train refuses it for another model: it changes the tiny model's stem and pretraining
model:
  size:
    patch_stem: conv
    patch_init: random
  pretrain:
    dense_weight: 1.0
train:
  lr: 1.0e-3
  grounding:
    dense_weight: 1.0
    target_weight: 1.0

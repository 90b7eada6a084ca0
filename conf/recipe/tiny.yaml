# @package _global_
# The tiny model's default recipe (train_app.yaml selects recipe=<model> when that file exists; a real
# checkpoint has none): recipe=grounded_dagger_x4pre_dec1, the embedded learner's best measured recipe (issue 12):
# recipe=grounded_dagger (the conv + dense base, the grounding terms, one DAgger round) on a base pretrained on
# 4x the worlds (recipe=grounded_dagger_x4pre), with the answers' waypoints printed to 1 decimal. Issue 12 asks
# every lever to be decided by measurement over seeds (reports/benchmarks/issue12_learner.md):
# - 1 decimal, measured as job=full_decimals1 against recipe=grounded_dagger_x4pre over 3 seeds: +5.1 pp
#   [+1.1, +9.1] overall SR pooled (p 0.025), Test SR 22-24 % in every seed (fifteenth session);
# - the 4x base, measured as job=full_pretrain_x4 against recipe=grounded_dagger over 3 seeds: +4.7 pp [+1.1, +8.7]
#   overall SR pooled (p 0.022; thirteenth session). Its cost: the base takes ~4x as long to build, once (34 min on
#   a slow 2-core machine; model.pretrain.worlds=120 gives the old one). A base on 8x the worlds
#   (job=full_pretrain_x8) grounds better still but does not lift SR (-2.0 pp overall, p 0.42);
# - recipe=grounded_dagger: +10.9 pp over recipe=plain (p 2e-8; ninth session).
# Every row of a study (variants and baselines) gets it alike, so an ablation stays an ablation.
# recipe=plain: the CPU-sized paper recipe without the stem, the grounding terms and DAgger (the first default).
defaults:
  - grounded_dagger_x4pre_dec1
  - _self_

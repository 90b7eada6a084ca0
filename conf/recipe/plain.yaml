# @package _global_
# The model's own training config and nothing more: for the tiny model, conf/train/tiny.yaml (the paper's
# recipe, CPU-sized: lr 3e-3, batch 8, 3 x 8,000 samples, decision weight 5) on the linear-patch base,
# without the conv stem, the grounding terms or DAgger. It was the tiny model's default until 2026-12-17,
# and every lever job measured against that default (conf/job/full_*) pins it, so that a lever row means what
# its report measured whatever the default. Test SR 4.0 +- 0 % over 3 seeds (reports/benchmarks/issue12_learner.md).
recipe_name: plain

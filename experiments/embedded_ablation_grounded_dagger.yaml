# @package _global_
# The embedded ablation (experiment=embedded_ablation: the eight variants and the five baselines, 2 seeds,
# two jobs at a time on one thread each) under recipe=grounded_dagger, the embedded learner's best measured
# recipe (issue 12): every trained row from the conv + dense base, with the grounding terms and one DAgger
# round on its own flights; nothing tuned per variant. The same as
#   dbfly-train experiment=embedded_ablation recipe=grounded_dagger
# and, since that recipe became the tiny model's default (2026-12-17), as experiment=embedded_ablation itself.
# Run in the sixth session of 2026-12-16 on the small benchmark (50 episodes per test split):
#   dbfly-train experiment=embedded_ablation_grounded_dagger data.root=outputs/demo/benchmark hydra.sweep.dir=<sweep>
#   dbfly-report report.sweep_dir=<sweep> report.out_dir=reports/embedded_ablation_grounded_dagger
#   dbfly-eval compare "+a=[<sweep>/*_full_seed42,<sweep>/*_full_seed1]" "+b=[<variant's two runs>]"
# Results: reports/benchmarks/issue12_learner.md, section "The embedded ablation under recipe=grounded_dagger".
defaults:
  - embedded_ablation
  - override /recipe: grounded_dagger
study: embedded_ablation_grounded_dagger

# @package _global_
# The embedded ablation (issue 12): the eight paper variants and the baselines (random, fixed, the
# zero-shot pretrained tiny base, TravelUAV-style, 3DG-VLN-style), 2 seeds each, with the tiny
# model's default recipe, on 150 episodes per test split. Every variant is trained the same way;
# nothing is tuned per variant. Run (two jobs at a time, one thread each):
#   dbfly-data generate benchmark=embedded data.root=outputs/embedded/benchmark
#   dbfly-train pretrain
#   dbfly-train experiment=embedded_ablation data.root=outputs/embedded/benchmark hydra.sweep.dir=outputs/embedded/sweep
#   dbfly-report report.sweep_dir=outputs/embedded/sweep report.out_dir=reports/embedded_ablation
#   dbfly-eval compare +a=<sweep>/<variant run> +b=<sweep>/<full run>   (per variant and seed, paired)
# Hypothesis, written before the twentieth session's run (seed 42 under recipe=grounded_dagger_x4pre_dec1, the
# default since the fifteenth session; the committed report is recipe=grounded_dagger's, DBFly at 11-15 % Test SR):
# the same signs as there, larger with DBFly at ~20 %: w/o VGSD, w/o C&V&S and TravelUAV-style far below DBFly
# (-10 pp or more overall), w/o C&V and w/o S below (-3 to -8), w/o SMDC below (-2 to -8), w/o Stop within +-4,
# w/o Corr and 3DG-VLN-style (an oracle detector) at or above it; random, fixed and zero-shot near 0. One seed
# reads training noise (~6.7 pp a seed) as effect, so this run alone decides no contrast.
defaults:
  - override /hydra/launcher: local_parallel
  - override /hydra/sweeper: dbfly_rows  # rows: baselines (job=...) and variants (variant=...)
study: embedded_ablation
threads: 1  # two jobs in parallel on two cores
train:
  num_workers: 0
  prefetch_workers: 1
eval:
  progress: false
  rerun: first:3
hydra:
  mode: MULTIRUN
  sweeper:
    rows: [job=random, job=fixed, job=zero_shot, variant=traveluav_style, variant=dg3vln_style, variant=full,
           variant=wo_vgsd, variant=wo_smdc, variant=wo_corr, variant=wo_stop, variant=wo_s, variant=wo_cv, variant=wo_cvs]
    params:
      seed: 42,1

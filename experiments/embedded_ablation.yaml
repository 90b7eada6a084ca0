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
defaults:
  - override /hydra/launcher: local_parallel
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
    params:
      +job: random,fixed,zero_shot,traveluav_style,dg3vln_style,full,wo_vgsd,wo_smdc,wo_corr,wo_stop,wo_s,wo_cv,wo_cvs
      seed: 42,1

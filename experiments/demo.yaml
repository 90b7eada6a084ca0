# @package _global_
# The embedded demo (make demo): the small procedural benchmark, the baselines (random, fixed,
# expert, the zero-shot base model, the two direct-mapping styles) and all eight
# variants with the tiny model, each evaluated on test / unobject / unscene, tracked in MLflow.
# CPU-sized: training capped at train.max_train_samples samples per variant.
# recipe=plain (the tiny model's training config alone, linear-patch base): at the demo's 1,000 samples a variant,
# recipe=grounded and recipe=grounded_dagger score SR 0 on every split as well (measured 2026-12-17,
# reports/benchmarks/issue12_learner.md), and their conv + dense base (~9 min to build here, against ~5) and
# DAgger flights would take the demo past its 25 min. The Makefile's pretrain step builds this recipe's base.
defaults:
  - override /hydra/launcher: local_parallel
  - override /hydra/sweeper: dbfly_rows  # rows: baselines (job=...) and variants (variant=...)
  - override /recipe: plain  # see below: the demo's budget gives SR 0 under the default recipe too
study: demo
threads: 1  # two jobs in parallel on two cores
train:
  max_train_samples: 1000
  max_epochs: 1  # the demo shows the platform; dbfly-train's default schedule is 3 x 8,000 samples
  max_val_samples: 16
  num_workers: 0  # jobs already run two at a time
  prefetch_workers: 1
eval:
  progress: false
  rerun: first:3
hydra:
  mode: MULTIRUN
  sweeper:
    rows: [job=random, job=fixed, job=expert, job=zero_shot, variant=traveluav_style, variant=dg3vln_style,
           variant=full, variant=wo_vgsd, variant=wo_smdc, variant=wo_corr, variant=wo_stop, variant=wo_s,
           variant=wo_cv, variant=wo_cvs]

# The tiny model's CPU-sized recipe (model=tiny selects it): the paper's (train/paper.yaml) with these.
defaults:
  - paper
  - _self_

lr: 3.0e-3
batch_size: 8
accumulate_grad_batches: 1
max_epochs: 3  # 3 passes over 8,000 samples (reports/benchmarks/issue4_model.md: the runs compared)
max_train_samples: 8000
val_fraction: 0.05  # CPU-sized runs keep a held-out slice of train (whole episodes) for validation (train=paper: 0)
num_workers: 0  # the views are prefetched and the text encodings cached: a loader worker would only compete for the 2 cores
prefetch_workers: 2  # render every training view up front on both cores
warmup_ratio: 0.05
decision_weight: 5.0  # the 4 decision tokens weigh 5x the ~45 waypoint-number tokens: without it, most runs never learn to stop

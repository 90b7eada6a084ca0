# The embedded ablation's benchmark (experiment=embedded_ablation): the small benchmark's train
# split (same seed, scenes and size: the tiny model's recipe is measured on it) with 150 episodes
# per test split, enough to resolve a ~10-point SR difference between variants pooled over 2 seeds.
defaults:
  - small
  - _self_
name: embedded
splits: {train: 400, test: 150, unobject: 150, unscene: 150}

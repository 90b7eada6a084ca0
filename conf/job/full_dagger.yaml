# @package _global_
# The full variant with one DAgger round (Ross et al. 2011): 2 passes of expert samples, then the
# model flies 64 train episodes, its visited states are relabelled by the expert and one more pass
# runs over the aggregate (3 passes in all, as recipe=plain's 3).
defaults:
  - override /variant: full
  - override /recipe: plain  # a lever measured against recipe=plain (the default until 2026-12-17)
train:
  max_epochs: 2
  dagger_rounds: 1
  dagger_episodes: 64
  dagger_states_per_episode: 8
  dagger_epochs: 1
job_name: full_dagger

# @package _global_
# job=full_conv_dense_grounded with two DAgger rounds in the same three passes: 1 pass of expert
# samples, then two rounds, each flying 128 train episodes (every visited state before a collision
# relabelled by the expert's plan from there) and one pass over the aggregate of all rounds.
# Hypothesis, written before the run (after job=full_conv_dense_grounded_dagger's seed 42 only):
# one round adds its states once, after the policy has mostly formed; a second round flies the
# policy that already learnt from the first, so it reaches the states that policy still fails on
# (early stops far from the target, flights past it). Expect SR at or above the one-round job's,
# with the same per-pass budget (the aggregates make the passes ~20-40 % longer).
defaults:
  - full_conv_dense_grounded
train:
  max_epochs: 1
  dagger_rounds: 2
  dagger_episodes: 128
  dagger_states_per_episode: null
  dagger_epochs: 1
job_name: full_conv_dense_grounded_dagger2

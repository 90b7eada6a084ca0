# @package _global_
# job=full_conv_dense_grounded with one DAgger round (Ross et al. 2011) in the same three passes:
# 2 passes of expert samples, then the model flies 128 train episodes, every visited state before a
# collision is relabelled by the expert's plan from there, and the third pass runs over the aggregate.
# Hypothesis, written before the run: the grounded model reaches the target horizontally (min
# horizontal distance < 10 m in ~18 of 50 Test episodes) but fails on its own states: it passes over
# the target at altitude without descending, or stops 10-20 m high. The expert never visits those
# states; relabelled, they say descend / hover-stop there. Expect the gain in SR through descents
# and stops near the target (fewer no-progress ends after a close pass), on every split.
defaults:
  - full_conv_dense_grounded
train:
  max_epochs: 2
  dagger_rounds: 1
  dagger_episodes: 128
  dagger_states_per_episode: null
  dagger_epochs: 1
job_name: full_conv_dense_grounded_dagger

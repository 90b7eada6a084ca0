# @package _global_
# job=full_conv_dense_grounded_dagger with every budget doubled: 16,000 expert samples (of the small
# benchmark's ~21k) in the same 2 + 1 passes, and a DAgger round of 256 flights. About twice the job's time
# (21.5-25 min a job measured here), so over the issue's 10-minute budget: a point on the learning curve, not a default.
# Hypothesis, written before the run: under recipe=grounded_dagger the model is still learning at the end
# (issue 4: repetition beat new samples at equal compute, i.e. more steps help), and its failures are far stops
# and wrong directions on its own states, which a larger DAgger aggregate covers better. If compute is what
# limits the learner, Test SR rises well above the 1x row's 14.7 +- 7.6 %; if it is the data or the
# model's capacity, it stays there.
defaults:
  - full_conv_dense_grounded_dagger
train:
  max_train_samples: 16000
  dagger_episodes: 256
job_name: full_conv_dense_grounded_dagger_x2

# @package _global_
# job=full_conv_dense_grounded_dagger on four times the train episodes (benchmark=small_wide: the small
# benchmark's scenes and test splits, 1,600 train episodes), at the same compute: 8,000 samples drawn from
# ~85k labels instead of ~21k, and the DAgger round's 128 flights from 1,600 starts. Needs that benchmark:
#   dbfly-data generate benchmark=small_wide data.root=outputs/wide/benchmark
#   dbfly-train experiment=learner_levers 'hydra.sweeper.rows=["job=full_conv_dense_grounded_dagger_wide"]' \
#     data.root=outputs/wide/benchmark
# (data.expect_train_episodes refuses any other train split by name).
# Hypothesis, written before the run: under recipe=grounded_dagger the model reads the direction from the views
# where the prompt's prior is wrong in 19-39 % of Test decisions and stops far from the target; 400 episodes
# give each (scene, target) only a few approaches. Four times the starts, targets and distractor layouts at
# the same number of samples should generalise better to Test's new episodes in the same scenes (more right
# directions where the prior is wrong, fewer far stops), less so to the unseen objects and scene style.
# Expect a higher Test SR; a repeat of issue 4's finding (repetition beats new samples at equal compute)
# would show as no gain or a loss.
defaults:
  - full_conv_dense_grounded_dagger
data:
  expect_train_episodes: 1600
job_name: full_conv_dense_grounded_dagger_wide

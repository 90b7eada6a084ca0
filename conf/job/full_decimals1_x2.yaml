# @package _global_
# job=full_decimals1 (the tiny default recipe, recipe=grounded_dagger_x4pre_dec1) with every fine-tuning budget
# doubled, as job=full_conv_dense_grounded_dagger_x2 doubled the 120-world recipe: 16,000 expert samples in the
# same 2 + 1 passes, and a DAgger round of 256 flights. About twice a job's time, so over the issue's 10-minute
# budget: a point on the default's learning curve, not a default.
# Hypothesis, written before the run (fifteenth session): on the 120-world base the doubling gave +2.9 pp overall
# SR on the small benchmark (p 0.18) and +3.6 pp on the embedded one (p 0.001). The 1-decimal default's failures
# are now mostly wrong stops (270 of its 450 test episodes) and flights that never come within 10 m (249), both
# decided on the model's own states, which a larger aggregate covers. Expect +3-5 pp overall against
# job=full_decimals1 over 3 seeds, Test SR ~26-28 %: if it reaches 30 %, the issue's target is a matter of step
# speed at this recipe; if it gains nothing, the default is limited by the model, not by its compute.
# Measured (fifteenth session, reports/benchmarks/issue12_learner.md): overall SR +3.3 pp [-0.7, +7.6] (p 0.16),
# Test SR 22.7 % as the default's (30 / 18 / 20), 24-28 min a job: not resolved, and not the way to 30 %.
# Hypothesis for its replication at seeds 3, 4, 5, 6, written before the run (eighteenth session): its three
# seeds' overall SR (26.7 / 25.3 / 28.7) lie above all six of the default's (10.7-24.0), unpaired +7.3 pp; but the
# default's own second draw of seeds fell 8 pp below its first. If doubling the budgets is a real lever, the new
# seeds' overall SR stays above the default's at the same seeds (seed level, 4 pairs) and near 25 %; if it falls
# to the default's ~16 %, the first draw was luck and compute is not the way to 30 % either.
# Measured (eighteenth session, same report): seeds 3 / 4 / 5 / 6 overall SR 26.7 / 23.3 / 19.3 / 24.7 % (Test 24 / 12 /
# 16 / 20); over 7 seeds overall 25.0 ± 2.8 %, +5.4 pp [-0.6, +11.4] unpaired against the default's six seeds
# (permutation p 0.044), Test SR 20.0 ± 5.3 %, +1.7 pp: a gain on the unseen splits at the edge of resolution, none
# on Test; ~2x a job's time, so not the default.
# Re-read (nineteenth session): with an eighth seed (7: overall 23.3 %) against the default's ten seeds, overall
# 24.8 +- 2.4 % against 20.7 +- 3.5 %, +4.1 pp [+0.2, +8.0] unpaired (p 0.048), Test +1.3 pp [-3.9, +6.5].
defaults:
  - full_decimals1
train:
  max_train_samples: 16000
  dagger_episodes: 256
job_name: full_decimals1_x2

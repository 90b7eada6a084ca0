# @package _global_
# The default recipe (recipe=grounded_dagger_x4pre, as job=full_pretrain_x4) with its answers' waypoints printed
# to 1 decimal (0.1 m) instead of the paper's 4: the target text, the grammar of constrained decoding and DAgger's
# relabelled answers alike (the top-level `decimals`). The base is the default's, unchanged (its hash does not
# read `decimals`). Issue 12, item 3 (faster steps) and the loss: a departure from the paper's example answer, for
# the tiny model only.
# Hypothesis, written before the run (fifteenth session): with the tiny tokenizer a default answer is ~69 tokens
# of a ~155-token sequence (system prompt 5 tokens, user prompt ~39, 32 visual); at 1 decimal it is ~52. The
# last three decimals (mm to 0.1 mm) cannot be read from 128 px views, so ~13 of the answer's tokens are noise
# the cross-entropy still asks the model to fit, and each is a decoding step in every flight. Dropping them
# should make a training step ~8-10 % faster and decoding ~25 % faster (a job ~1 min shorter), and give the
# decision and the waypoints' meaningful digits more of the gradient: overall SR +0-4 pp over 3 seeds against
# the default (outputs of job=full_pretrain_x4). The flights themselves change by at most 0.05 m a waypoint.
# If SR does not move, the digits were never what limited the learner, and the shorter job is still a speed lever.
# Measured (fifteenth session, reports/benchmarks/issue12_learner.md): overall SR +5.1 pp [+1.1, +9.1] (p 0.025),
# Test SR 24 / 22 / 22 %, 0.90x a job's time on the same machine: adopted (recipe=grounded_dagger_x4pre_dec1).
defaults:
  - full_pretrain_x4
decimals: 1
job_name: full_decimals1

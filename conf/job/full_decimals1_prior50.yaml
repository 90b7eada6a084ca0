# @package _global_
# The default recipe (job=full_decimals1) with direction prior dropout: half of the training samples (the expert
# samples and DAgger's relabelled ones alike, seeded) show another direction prior in their prompt, drawn
# uniformly from the other three; the answers and the corridor state stay as labelled (train.prior_dropout,
# data/prior_dropout.py). Evaluation prompts are unchanged. A training-time augmentation, not the paper's recipe.
# Hypothesis, written before the run (seventeenth session): the prompt's prior is wrong in 60 % of the default's
# Test decisions (507 of 848 for job=full_decimals1_teacher), the learner copies it in ~64 % of its decisions and
# is right in only ~26 % of those where it is wrong. On a dropped sample the prior token tells nothing, so only
# the views can lower the direction's loss: the prior copied less (< 55 %), right where the prior is wrong more
# (> 30 %), overall SR +0-5 pp over 3 seeds against job=full_decimals1, at the same time a job. The risk: the base
# grounds weakly (held-out 'where is it' 29 %, majority 26 %), so where the views cannot tell, the learner loses
# the prior's help too (at the first steps the prior is the target's direction), and SR falls. A fall would say
# the prior is worth more to this learner than the copying costs it.
# Measured (seventeenth session, reports/benchmarks/issue12_learner.md): overall SR -1.6 pp [-5.3, +2.2] (p 0.51),
# Test SR 22 / 24 / 16 %; right where the prior is wrong 21.7 % against 25.7 %: no effect, and not through the views
# (the learner does not read the direction from them more when the prior tells nothing). Not adopted.
defaults:
  - full_decimals1
train:
  prior_dropout: 0.5
job_name: full_decimals1_prior50

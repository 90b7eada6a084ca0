# @package _global_
# job=full_pretrain_x4 on a base pretrained on 8x the worlds (960 instead of 120, each seen twice: 8x the default
# base's steps, twice the 4x base's; its own hash, built once, ~70 min on a slow 2-core machine). Issue 12: a
# second point of the pretraining-compute curve, after the first base lever that moved SR.
# Hypothesis, written before the run (fourteenth session): the 4x base grounded +4.3 pp better on held-out worlds
# (35.7 % against 31.4 %) and lifted overall SR by +4.7 pp, through fewer collisions and more stops near the
# target; a 240-world base at the default's steps grounded no better, so the gain is the steps. The default's
# wrong stops are ~19 m off horizontally with the target ~70 deg off the heading (it flies past or beside the
# target, then stops low), and "where in the view" is still at the most common answer. Twice the steps again
# should lift held-out grounding by a smaller step (log-linear: ~+2 pp, "where" above its majority), and overall
# SR by +1-3 pp over 3 seeds against job=full_pretrain_x4. If grounding rises and SR does not, more base compute
# is no longer the lever; if neither moves, the base has saturated at this size.
# Measured (fourteenth session, reports/benchmarks/issue12_learner.md): 58.9 min to build (an upper bound), held-out
# exact match +3.7 pp over the 4x base (p 6e-5), overall SR -2.0 pp [-6.4, +2.4] (p 0.42, 3 seeds): not adopted.
defaults:
  - full_pretrain_x4
model:
  pretrain:
    worlds: 960
job_name: full_pretrain_x8

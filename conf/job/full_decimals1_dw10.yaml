# @package _global_
# The default recipe (job=full_decimals1) with the decision tokens weighted 10x instead of 5x in the loss
# (train.decision_weight: the 4 decision values before the waypoints; eq. 13 is the plain mean, weight 1).
# Hypothesis, written before the run (sixteenth session): the weight 5 was chosen when an answer carried ~45
# waypoint-number tokens, ~13 of them noise; at 1 decimal it carries ~30, so the decision's share of the loss has
# already grown, and that change lifted SR (+5.1 pp). The failures left are decisions: the model copies the
# prompt's direction prior in 58-72 % of its decisions and is right in only 16-28 % of those where the prior is
# wrong, and 270 of 450 episodes end with a wrong stop. A larger decision share should push more of the gradient
# into reading the target's direction and nearness from the views: overall SR +0-4 pp over 3 seeds against
# job=full_decimals1, at the same time a job. If SR falls, the waypoints' share is what the 1-decimal gain came
# from, and the weight should go the other way.
# Measured (sixteenth session, reports/benchmarks/issue12_learner.md): overall SR -7.6 pp [-11.8, -3.6]
# (p 0.0004), Test SR 20 / 4 / 22 %; the prior copied in 73 % of decisions against 64 %, fewer stops and more
# collisions: a resolved loss by the pooled episode test, not adopted. At the seed level (seventeenth session, one
# difference per seed pair) it is -7.6 pp [-24.3, +9.2]: not resolved there.
defaults:
  - full_decimals1
train:
  decision_weight: 10.0
job_name: full_decimals1_dw10

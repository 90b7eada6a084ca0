# @package _global_
# The default recipe (job=full_decimals1) with the decision tokens weighted 2.5x instead of 5x in the loss
# (train.decision_weight: the 4 decision values before the waypoints; eq. 13 is the plain mean, weight 1).
# Hypothesis, written before the run (seventeenth session): the weight 10 row (job=full_decimals1_dw10) lost
# -7.6 pp overall, with the direction copying the prompt's prior more (73 % of decisions against 64 %), fewer
# stops and more ground collisions. Its header said: if SR falls, the weight should go the other way. A smaller
# decision share leaves more of the gradient to the waypoints (the flight itself: how high, how far), whose
# 1-decimal digits are now all readable; a heavier decision term seems to make the prior the cheapest way to fit
# the direction token. Expected: overall SR +0-4 pp over 3 seeds against job=full_decimals1, the prior copied
# less, at the same time a job. The risk is the stop: weight 5 was chosen (4-decimal plain recipe) because at
# weight 1 most runs never learnt to stop; if the stops fall away here, the weight is bounded from both sides.
# Measured (seventeenth session, reports/benchmarks/issue12_learner.md): overall SR -4.2 pp [-8.2, -0.2] (p 0.042),
# Test SR 16 / 12 / 20 %; the prior copied in 70.6 % of decisions against 64.2 %, right where it is wrong 16.7 %
# against 25.7 %: a loss by the pooled episode test, as the weight 10's (same shape), not adopted. At the seed
# level -4.2 pp [-12.7, +4.3]: not resolved; neither weight beside 5 has shown a gain.
defaults:
  - full_decimals1
train:
  decision_weight: 2.5
job_name: full_decimals1_dw2p5

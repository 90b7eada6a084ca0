# @package _global_
# job=full_decimals1 (the tiny default recipe, recipe=grounded_dagger_x4pre_dec1) with the mirror augmentation:
# each training access (the expert's samples and DAgger's) shows the sample mirrored left-right with probability
# 0.5 (train.mirror; data/mirror.py): both views flipped, left <-> right in the direction, corridor state,
# diagnosis, maneuver and the prompt's prior, every waypoint's y negated, the grounding terms' token labels
# flipped with the views. The same steps, renders and flights as the default: only what a step shows changes.
# Hypothesis, written before the run (nineteenth session): the default's failures are flights that never come within
# 10 m of the target (55 % of them) and a direction read wrongly where the prompt's prior is wrong (74 % of those
# decisions): reading the views at range, not compute (doubling every budget gave ~0 on Test). A mirror gives every
# lateral state its opposite, so the 8,000 samples cover twice the (view, direction) configurations and the
# direction cannot be fitted from left/right asymmetries of the train scenes. Expect the direction right where the
# prior is wrong to rise (25.7 % -> 30 %+) and overall SR +2-5 pp against the default over its six seeds; if SR does
# not move, the learner's limit is not the variety of lateral cases but the resolution of what it sees at range.
# Measured (nineteenth session, reports/benchmarks/issue12_learner.md): 8 seeds (42, 1-7) paired with the default's,
# overall SR 22.2 +- 2.5 % against 20.8 +- 4.5 %, +1.4 pp [-3.9, +6.7] (sign-flip p 0.61); Test SR 19.2 % against
# 19.0 %, +0.3 pp; the direction right where the prior is wrong in 20.5 % of those decisions (the default's runs at
# 42, 6, 7: 17.4 %), flights never within 10 m 53 %: the mechanism did not happen. Not an effect, not adopted.
defaults:
  - full_decimals1
train:
  mirror: 0.5
job_name: full_decimals1_mirror

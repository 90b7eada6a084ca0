# @package _global_
# The default recipe (job=full_decimals1) with the fine-tuning's target term weighted 3 instead of 1
# (train.grounding.target_weight, model/finetune_grounding.py: at the prompt's last position a head predicts
# which visual token shows the instruction's target, or "not in view"). Not the paper's recipe (eq. 13 alone).
# Hypothesis, written before the run (sixteenth session): the default's failures are mostly navigation, not the
# stop: of 450 episodes over 3 seeds x 3 splits, 249 never come within 10 m horizontally, and in the 51 % of the
# decisions where the prompt's prior is wrong the direction is right in only 26 %. The target term is the one
# signal that asks for the instruction-conditional lookup on every state (the answer's direction word equals the
# prior in most), and it carried most of the grounding terms' gain when they were introduced (+4.0 pp of +6.0).
# Three times its weight should make the lookup, and so the direction where the prior is wrong, read the views
# more: overall SR +0-4 pp over 3 seeds against job=full_decimals1, at the same time a job. If the direction
# reading rises and SR does not, the lookup is not what the answer's decisions use.
# Measured (sixteenth session, reports/benchmarks/issue12_learner.md): overall SR -13.3 pp [-17.3, -9.3]
# (p 2e-10), Test SR 12 / 0 / 14 %; the direction right in 9 % of the decisions where the prior is wrong against
# 26 %, 131 collisions against 30: a resolved loss by the pooled episode test, not adopted. At the seed level
# (seventeenth session) -13.3 pp [-32.4, +5.8], all three pairs negative: likely harmful, not resolved there.
defaults:
  - full_decimals1
train:
  grounding:
    target_weight: 3.0
job_name: full_decimals1_tw3

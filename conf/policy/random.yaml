# Random body-frame waypoints in the expert's step range; random stop (lower bound).
name: random
_target_: dbfly.policy.baselines.RandomPolicy
seed: ${seed}
step_range: [0.3, 1.2]
max_climb_ratio: 0.5
stop_prob: 0.05

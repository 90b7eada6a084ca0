# Replays the expert trajectory from the UAV's pose: the upper bound and a protocol check.
name: expert
_target_: dbfly.policy.baselines.ExpertPolicy
stride: 1
search_window: 30

# A fixed forward path, never stopping (lower bound).
name: fixed
_target_: dbfly.policy.baselines.FixedPolicy
spacing: 1.0
descent: 0.0

# Stop when the predicted waypoints have converged (eq. 11 on the prediction, small total motion).
_target_: dbfly.policy.stopping.ThresholdStop
eps_m: 0.5
eps_kappa: 0.0
max_displacement: 2.0

# Oracle detector: target mask visible and depth at its centre under 18 m (TravelUAV's threshold).
_target_: dbfly.policy.stopping.DetectorStop
max_depth: 18.0
views: [front, down]
min_pixels: 1

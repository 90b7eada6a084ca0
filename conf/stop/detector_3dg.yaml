# Oracle detector: target mask visible and depth at its centre under 8 m (3DG-VLN's threshold).
_target_: dbfly.policy.stopping.DetectorStop
max_depth: 8.0
views: [front, down]
min_pixels: 1

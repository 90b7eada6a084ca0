# Label thresholds of the paper (appendix A.1); any key of dbfly.deliberation.Thresholds
# can be overridden here, e.g. +deliberation.overrides.eps_m=0.4 (the closed loop's corridor state uses them too)
preset: paper
overrides: {}

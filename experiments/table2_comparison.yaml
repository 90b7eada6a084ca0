# @package _global_
# Table 2: comparison with the baselines (paper rows Random, Fixed, Qwen3-VL-8B zero-shot,
# TravelUAV, 3DG-VLN, DBFly). Ours: the two direct-mapping baselines are re-implementations
# in the style of those methods. Run: dbfly-train experiment=table2_comparison [seed=0,1,2]
defaults:
  - override /hydra/sweeper: dbfly_rows
study: table2_comparison
hydra:
  mode: MULTIRUN
  sweeper:
    rows: [job=random, job=fixed, job=zero_shot, variant=traveluav_style, variant=dg3vln_style, variant=full]

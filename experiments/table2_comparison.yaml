# @package _global_
# Table 2: comparison with the baselines (paper rows Random, Fixed, Qwen3-VL-8B zero-shot,
# TravelUAV, 3DG-VLN, DBFly). Ours: the two direct-mapping baselines are re-implementations
# in the style of those methods. Run: dbfly-train experiment=table2_comparison [seed=0,1,2]
study: table2_comparison
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +job: random,fixed,zero_shot,traveluav_style,dg3vln_style,full

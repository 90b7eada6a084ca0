# @package _global_
# Table 3: ablation of the deliberation components. Run: dbfly-train experiment=table3_ablation
study: table3_ablation
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: full,wo_vgsd,wo_smdc,wo_corr,wo_stop

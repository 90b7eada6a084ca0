# @package _global_
# Table 4 (appendix): the effect of sampling. Run: dbfly-train experiment=table4_sampling
study: table4_sampling
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      variant: wo_cv,wo_cvs,wo_s,full

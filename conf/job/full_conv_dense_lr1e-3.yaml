# @package _global_
# job=full_conv_dense fine-tuned at lr 1e-3 instead of 3e-3 (issue 12): from that base, 2 of 3 seeds
# at 3e-3 never learnt to stop and the one that did copied the prompt's prior as before. A lower
# lr keeps more of the base's grounding (a hypothesis; measured over 3 seeds in the report).
defaults:
  - full_conv_dense
train:
  lr: 1.0e-3
job_name: full_conv_dense_lr1e-3

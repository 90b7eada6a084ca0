# Data parallel over the node's GPUs. With Hydra, Lightning re-launches the script in each rank:
# dbfly-train forces hydra.run.dir to the rank-0 directory (see README, multi-GPU).
defaults:
  - gpu
devices: -1
strategy: ddp

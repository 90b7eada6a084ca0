# Fully sharded data parallel (large models); activation checkpointing recommended.
defaults:
  - gpu
devices: -1
strategy:
  _target_: lightning.pytorch.strategies.FSDPStrategy
  sharding_strategy: FULL_SHARD
  state_dict_type: sharded

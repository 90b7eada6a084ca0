# SLURM through hydra-submitit-launcher: one SLURM task per GPU. Use with trainer=gpu (one GPU
# per job) or trainer=ddp with tasks_per_node = gpus_per_node (Lightning reads SLURM's env).
# Evaluation of a large split can be sharded across an array: eval.num_shards=N
# eval.shard_index=0,1,...,N-1 (a multirun sweep), then `dbfly-eval metrics hydra.run.dir=RUN`
# merges the shards written into the same run directory.
defaults:
  - submitit_slurm
timeout_min: 720
nodes: 1
gpus_per_node: 1
tasks_per_node: 1
cpus_per_task: 8
mem_gb: 64
partition: null  # your cluster's GPU partition
array_parallelism: 16
setup: []  # e.g. ["source .venv/bin/activate"]

# Lightning DDP over `devices` per node × `num_nodes` (under SLURM, match the launcher's tasks_per_node).
defaults:
  - gpu
strategy: ddp
devices: 4
num_nodes: 1
sync_batchnorm: true
use_distributed_sampler: false  # occbench's EpochSampler shards itself, without repeating eval samples

# SLURM through submitit (pip install -e '.[slurm]'); chosen by `make ablations LAUNCHER=submitit_slurm`.
# Override per cluster, e.g. ARGS='overrides=["hydra.launcher.partition=gpu","hydra.launcher.account=myproj","trainer=gpu"]'.
defaults:
  - submitit_slurm

partition: null          # the cluster's GPU partition
account: null
gpus_per_node: 1         # with trainer=ddp: = trainer.devices
tasks_per_node: 1        # with trainer=ddp: = trainer.devices (one task per GPU)
nodes: 1                 # with trainer=ddp: = trainer.num_nodes
cpus_per_task: 8
mem_gb: 64
timeout_min: 1440        # a paper-scale run is 24–30 epochs
max_num_timeout: 3       # requeue on timeout; the job resumes from its last.ckpt (the sweep sets resume=true)

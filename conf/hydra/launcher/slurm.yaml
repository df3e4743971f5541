# @package hydra.launcher
# A sweep on a SLURM cluster through submitit: one array job, one task per sweep job.
#   python -m styleshot.run hydra/launcher=slurm hydra.launcher.partition=gpu tracking=server -m seed=42,56,73
# Jobs on several nodes share the tracking server (tracking=server, MLFLOW_TRACKING_URI), not a disk.
defaults:
  - submitit_slurm

partition: null          # the cluster's default partition
timeout_min: 240         # per job; a quick fine-tune takes ~20 min on 1 core, a quick SAC base ~1 h
cpus_per_task: 2         # set threads=${hydra:launcher.cpus_per_task} to give torch all of them
gpus_per_node: 0         # device=cuda is not read yet: the networks stay on the CPU
mem_gb: 16
nodes: 1
tasks_per_node: 1
array_parallelism: 16    # at most this many jobs of the sweep at once
max_num_timeout: 0       # submitit's requeue on timeout (0: none)
setup: []                # shell lines run before each job, e.g. ["source .venv/bin/activate"]

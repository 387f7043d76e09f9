# @package hydra.launcher
# SLURM sweeps (hydra-submitit-launcher): -m ... hydra/launcher=slurm hydra.launcher.partition=gpu
# A pre-empted job is requeued into its own directory and resumes from its checkpoints.
defaults:
  - submitit_slurm
partition: null             # the cluster's partition
timeout_min: 720            # the job's time limit [min]; the paper preset's RL stage ~12 h on a GPU
cpus_per_task: 8            # env workers + the learner
gpus_per_node: 1            # 0 for CPU-only runs (then device=cpu)
tasks_per_node: 1
mem_gb: 32
nodes: 1
array_parallelism: 8        # jobs of the sweep running at once
max_num_timeout: 3          # requeues after a pre-emption or a time-out
name: ${hydra.job.name}

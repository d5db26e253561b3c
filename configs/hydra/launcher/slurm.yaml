# SLURM launcher for lumenseg-cv / any multirun: `hydra/launcher=slurm`.
# Needs hydra-submitit-launcher (`pip install -e ".[slurm]"`); it is not installed by default.
# One SLURM job per (model, lr, batch size, fold). A job that is preempted or hits its time limit
# is requeued by submitit and resumes from its own run folder (train resume=auto), and finished
# jobs are skipped, so re-submitting the same sweep only runs what is missing.
# Adjust partition/account/gpus to your cluster, e.g.
#   lumenseg-cv experiment=paper hydra/launcher=slurm hydra.launcher.partition=gpu
defaults:
  - submitit_slurm

timeout_min: 240               # wall time per job (min)
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
account: null
qos: null
max_num_timeout: 3             # requeue a job at most this many times after a timeout/preemption
array_parallelism: 32          # at most this many jobs at once
name: ${hydra.job.name}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
setup: null                    # e.g. ["source .venv/bin/activate"]
additional_parameters: {}

# One SLURM job per sweep point, through Hydra's submitit launcher (the optional `slurm` extra:
# `pip install -e ".[slurm]"`), with Lightning's DDP inside each job:
#
#   python train.py -m hydra/launcher=slurm hparams_search=ablation trainer=ddp \
#     trainer.devices=4 trainer.num_nodes=1 hydra.launcher.partition=gpu
#
# SLURM starts nodes x tasks_per_node tasks; each task runs this sweep point's train.py job and
# Lightning's SLURMEnvironment (detected from SLURM_* variables, no plugin to configure) gives it its
# rank, so trainer.devices must be a number here (not "auto"), equal to the GPUs per node.
# Requeue: submitit signals the job signal_delay_s before its time limit (or on preemption) and puts
# it back in the queue, at most max_num_timeout times for time-outs; the requeued job has the same
# config and run directory and continues from its own checkpoints/last.ckpt (see docs/scaling.md).
# The sweep directory must be on a file system every node sees.
defaults:
  - submitit_slurm

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
nodes: ${trainer.num_nodes}
tasks_per_node: ${trainer.devices}
gpus_per_node: ${trainer.devices}
cpus_per_task: 8
mem_gb: 64
# Per attempt; a longer run goes on after a requeue.
timeout_min: 720
max_num_timeout: 5
signal_delay_s: 120
# Site-specific: set on the command line or in the git-ignored conf/local/default.yaml.
partition: null
account: null
# Shell lines run before the job, e.g. ["module load cuda/12.4", "source .venv/bin/activate"].
setup: []

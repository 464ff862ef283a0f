# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.loggers.wandb.html
# Weights & Biases, offline by default: the run is written under <run dir>/wandb and nothing leaves the
# machine; `wandb sync <run dir>/wandb/offline-run-*` uploads it later, or set
# logger.wandb.offline=false (after `wandb login`) to stream. Needs `pip install -e ".[wandb]"`.
wandb:
  _target_: lightning.pytorch.loggers.wandb.WandbLogger
  save_dir: ${paths.output_dir}
  offline: true
  project: undemon
  name: ${task_name}
  tags: ${tags}
  group: ""
  job_type: ${task_name}
  log_model: false   # checkpoints stay in <run dir>/checkpoints
  prefix: ""

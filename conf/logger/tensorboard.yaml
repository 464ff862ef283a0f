# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.loggers.tensorboard.html
# Event files in <run dir>/tensorboard (a resumed run appends to the same directory, so its curves
# continue). At the end the config and the final val/test metrics (hp/val/*, hp/test/*) go to the
# HParams tab: one row per run, so the jobs of a sweep compare side by side.
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
  default_hp_metric: false
  log_graph: false
  prefix: ""

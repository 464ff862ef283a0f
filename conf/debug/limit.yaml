# @package _global_
# A few batches of every loop (full pipeline, checkpoints and loggers included): `python train.py debug=limit`.
defaults:
  - default

trainer:
  max_steps: 6
  val_check_interval: 3
  limit_train_batches: 3
  limit_val_batches: 2
  limit_test_batches: 2

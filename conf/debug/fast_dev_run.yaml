# @package _global_
# One training, validation and test batch, to find crashes fast: `python train.py debug=fast_dev_run`.
# Lightning drops loggers and checkpoints then, so lr_monitor (it needs a logger) is off; the final
# weights are tested.
defaults:
  - default

trainer:
  fast_dev_run: true

callbacks:
  lr_monitor: null

test_ckpt: last

# @package _global_
# About a minute end to end on the `tiny` synthetic world: the same outputs as the default run
# (metrics.json with test + baseline, checkpoints, TensorBoard), for tests and quick tries. Numbers
# from it mean nothing. `python train.py experiment=smoke model=d trainer.max_steps=20`.
defaults:
  - override /data: synthetic
  - override /model: d_dis_p

data:
  synthetic:
    preset: tiny
  height: 64
  width: 128
  batch_size: 2
  num_workers: 0

model:
  init_disp: 0.03
  optim:
    lr: 1.0e-3

trainer:
  max_steps: 40
  val_check_interval: 20
  log_every_n_steps: 5
  num_sanity_val_steps: 0
  enable_model_summary: false

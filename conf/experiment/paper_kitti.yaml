# @package _global_
# The paper's recipe (UnDEMoN 2.0, Sec. 4): KITTI raw Eigen split at 256x512, batch 4, 240K iterations,
# Adam(0.9, 0.99) lr 1e-4 halved at 3/5 and 4/5 of the steps, all lambdas 1.0, lambda_ds = 0.1/2^s,
# flip/crop/colour augmentation (data.augment defaults). ~25 h on a GTX-1080 in the paper.
defaults:
  - override /data: kitti_eigen
  - override /model: d_dis_p
  - override /trainer: gpu

seed: 8964   # UnDEMoN v1's seed

data:
  height: 256
  width: 512
  batch_size: 4
  num_frames: 3

model:
  init_disp: null
  optim:
    lr: 1.0e-4

trainer:
  max_steps: 240000
  val_check_interval: 5000
  log_every_n_steps: 100

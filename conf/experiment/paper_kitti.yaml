# @package _global_
# The paper's recipe (UnDEMoN 2.0, Sec. 4): KITTI raw Eigen split at 256x512, 240K iterations,
# Adam(0.9, 0.99) lr 1e-4 halved at 3/5 and 4/5 of the steps, all lambdas 1.0, lambda_ds = 0.1/2^s,
# flip/crop/colour augmentation (data.augment defaults), L3ap from t+1 unmasked (model.loss.l3ap
# default). ~25 h on a GTX-1080 in the paper. Every value, with the paper's and UnDEMoN v1's, and why:
# docs/paper_recipe.md. Data preparation (archives, tree check, JPEG): docs/kitti.md.
defaults:
  - override /data: kitti_eigen
  - override /model: d_dis_p
  - override /trainer: gpu

seed: 8964   # the paper states none: UnDEMoN v1's
test_ckpt: last   # the paper selects no checkpoint on ground truth: the weights after the last step

data:
  height: 256
  width: 512
  batch_size: 4   # the paper states none: UnDEMoN v1's
  num_frames: 2

model:
  init_disp: null
  optim:
    lr: 1.0e-4

trainer:
  max_steps: 240000
  val_check_interval: 5000
  log_every_n_steps: 100

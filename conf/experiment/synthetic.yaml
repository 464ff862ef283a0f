# @package _global_
# The default recipe (`python train.py`): UnDEMoN 2.0 (d_dis_p) on the `default` synthetic world, sized
# to finish (data generation, training, validation, test) in about 10 minutes on a 2-core CPU.
#
# Why it departs from the paper's recipe (experiment=paper_kitti):
# - 64x128 instead of 256x512: 16x fewer pixels per step; the synthetic scenes have no fine detail the
#   lower resolution would lose.
# - lr 1e-3 instead of 1e-4, batch 8: at 1e-4 the disparity barely moves from its initial value in the
#   few hundred steps a CPU affords (measured: 128x256 at lr 1e-4 stayed at its initial near-constant
#   disparity for 400 steps).
# - DispNet output bias initialised to 0.03 of the width (init_disp) instead of 0.15 (zero bias):
#   the synthetic disparities are a few percent of the width; starting at 5x the true disparity puts
#   most warped pixels on the wrong texture, where the bilinear sampler's gradient is uninformative.
# The loss, its weights, the lr schedule shape (halved at 3/5 and 4/5) and the nets are the paper's.
#
# Status (measured 2026-12-12 on the shared 2-core CPU, load 6-9): after 400 steps the test abs rel is
# 0.221 against 0.171 for the train-set-mean baseline (val abs rel 0.282 / 0.241 / 0.211 / 0.187 at
# steps 100-400, still falling): this recipe does NOT yet reach the issue's 0.7x target. Batch 4 made the
# same progress per sample (no gain per CPU second). Open levers: more steps (time budget), lr,
# augmentation off for the short run.
defaults:
  - override /data: synthetic
  - override /model: d_dis_p

data:
  synthetic:
    preset: default
  height: 64
  width: 128
  batch_size: 8
  num_workers: 1

model:
  init_disp: 0.03
  optim:
    lr: 1.0e-3

trainer:
  # ~1 s per step on an idle 2-core CPU (b8, 64x128, three nets): ~7 minutes of training.
  max_steps: 400
  val_check_interval: 100
  log_every_n_steps: 20
  num_sanity_val_steps: 0

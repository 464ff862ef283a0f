# @package _global_
# The default recipe (`python train.py`): UnDEMoN 2.0 (d_dis_p) on the `default` synthetic world, sized
# so that data generation, training, validation and test finish within 15 minutes on a 2-core CPU.
#
# Why it departs from the paper's recipe (experiment=paper_kitti):
# - 64x128 instead of 256x512: 16x fewer pixels per step. (64x256 at batch 4, the same cost per step,
#   learnt more slowly per step: val abs rel 0.187 vs 0.169 after 200 steps.)
# - lr 1e-3 instead of 1e-4, batch 8: at 1e-4 the disparity barely moves from its initial value in the
#   few hundred steps a CPU affords (measured: 128x256 at lr 1e-4 stayed at its initial near-constant
#   disparity for 400 steps).
# - DispNet output bias initialised to 0.03 of the width (init_disp) instead of 0.15 (zero bias): the
#   synthetic disparities are a few percent of the width; starting at 5x the true disparity puts most
#   warped pixels on the wrong texture, where the bilinear sampler's gradient is uninformative.
# - No augmentation: in a run this short it costs more than it gives (val abs rel after 200 steps 0.241
#   with the paper's flips, crops and colour changes in fp32, 0.169 without them in bf16; the two runs
#   also differed in precision and schedule length, 400 vs 800 steps, so the comparison is indicative).
# - L1ap leaves out the pixels whose match falls outside the other view (loss.mask_out_of_view).
# - bf16 autocast where the CPU has native bf16 units (AMX / AVX512-BF16): the step is ~1.6x faster;
#   fp32 elsewhere (${undemon_cpu_precision:}). The losses stay in fp32.
# - Decoded images cached in memory (data.cache_mb): after the first epoch no PNG is decoded again.
# - Fused Adam (model.optim.fused): one kernel per update instead of per-parameter loops, the same
#   update to float rounding; 25-55 ms instead of 200-230 ms per step on 2 cores (benchmarks/README.md).
# - Validation/test against the world's exact camera depth (data.gt_source=dense, the role KITTI's
#   annotated depth maps play for real data) rather than the Velodyne protocol, whose LiDAR-x depth is
#   0.27 m further than any camera can see (abs rel 0.03 for a perfect prediction) and which covers only
#   the rows below the top beam. eval.py gives the LiDAR protocol figures for the same checkpoint.
# - 400 steps, validation at 200 and 400: measured end to end (`python train.py` on an empty data dir,
#   2026-12-12 11:54 UTC, 2-core VM with 4 % of its CPU stolen by the hypervisor) 332 s including 43 s
#   of data generation; test abs rel 0.1592 vs 0.2667 for the train-set mean (ratio 0.597). Before the
#   SSIM rewrite and fused Adam the same took 581 s (ratio 0.625); 500 steps then gave ratio 0.582 in
#   922 s under 17 % steal.
# The loss, its weights, the lr schedule shape (halved at 3/5 and 4/5) and the nets are the paper's.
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
  gt_source: dense
  cache_mb: 256
  augment:
    enabled: false

model:
  init_disp: 0.03
  loss:
    mask_out_of_view: true
  optim:
    lr: 1.0e-3
    fused: true

trainer:
  precision: ${undemon_cpu_precision:}
  max_steps: 400
  val_check_interval: 200
  log_every_n_steps: 20
  num_sanity_val_steps: 0

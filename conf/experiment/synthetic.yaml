# @package _global_
# The default recipe (`python train.py`): UnDEMoN 2.0 (d_dis_p) on the `default` synthetic world, sized
# for a 2-core CPU. One line per departure from the paper's recipe (experiment=paper_kitti); the
# measurement behind each is in docs/results.md §1.5 and §8. The loss, its weights, the lr schedule shape
# (halved at 3/5 and 4/5) and the nets are the paper's (He-initialised, on centred images: §8.1).
data:
  height: 64       # 64x256 instead of 256x512: 8x fewer pixels per step; 256 wide for far disparities
  width: 256
  batch_size: 8    # monodepth's 8; the paper states none, paper_kitti takes UnDEMoN v1's 4
  num_frames: 2    # the paper's snippet {I_t, I_t+1}: L3ap (form paper) trains no t-1 pose
  num_workers: 1
  dataset:
    gt_source: dense # val/test on the world's exact camera depth, not LiDAR-x (eval.py gives LiDAR-x)
    cache_mb: 256    # decoded images kept in memory: no PNG decoded twice (not in the paper)
  augment:
    enabled: false # no flips/crops/colour changes: they slowed learning in a run this short

model:
  max_disp: 0.1    # 0.1 of the width instead of 0.3: the world's nearest 1 % (3 m) is at 0.1
  init_disp: 0.03  # disparity starts at 0.03 of the width instead of 0.15, near the world's disparities
  loss:
    terms:
      L1ap: {mask_out_of_view: true}  # pixels whose match falls outside the other view do not count
  optim:
    lr: 1.0e-3     # 1e-3 instead of 1e-4: at 1e-4 the disparity hardly moves in a few hundred steps
    fused: true    # fused Adam: the same update in one kernel, faster on the CPU

trainer:
  max_steps: 400   # 400 instead of 240K steps, validation at 200 and 400
  val_check_interval: 200
  log_every_n_steps: 20
  num_sanity_val_steps: 0

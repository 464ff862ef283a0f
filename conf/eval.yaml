# python eval.py ckpt_path=PATH [data=kitti_eigen data.root=DIR] [eval=eigen|kitti_stereo|odometry] [eval.KEY=VALUE]
#
#   python eval.py ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt          # synthetic world, Eigen-like
#   python eval.py ckpt_path=C data=kitti_eigen data.root=/data/kitti_raw         # Table 1, 80 m
#   python eval.py ckpt_path=C data=kitti_eigen data.root=D eval.max_depth=50     # Table 1, 50 m
#   python eval.py ckpt_path=C data=kitti_stereo data.root=/data/kitti_2015 eval=kitti_stereo   # Table 2
#   python eval.py ckpt_path=C data=kitti_odom data.root=/data/odometry eval=odometry           # Table 3
#
# The `data` group is the training one (conf/data/); its test split is evaluated unless `split` is set.
# With data=synthetic the protocol picks the synthetic world's matching dataset (raw / stereo_2015 /
# odometry). Writes eval_metrics.json, per_image.csv, metrics.md (+ disparities.npy, trajectories) into
# the run directory below.
defaults:
  - _self_
  - data: synthetic
  - paths: default
  - eval: eigen

task_name: eval
ckpt_path: ???        # a checkpoint written by train.py
split: null           # a split file overriding the data config's test split

# Every protocol setting (undemon.eval.runner.EvalSettings); conf/eval/<protocol>.yaml sets its own.
eval:
  protocol: eigen
  crop: garg            # garg (published tables) | eigen | none
  min_depth: 1.0e-3
  max_depth: 80.0       # 80 or 50 (the "cap 50 m" rows): moves both the GT mask and the prediction clamp
  gt: lidar_x           # lidar_x (the protocol: LiDAR-x depth) | camera_z (same scan) | dense (proj_depth PNG)
  median_scaling: false # per-image median scaling: monocular models only, never for UnDEMoN
  post_process: false   # monodepth flip post-processing (5 % ramps), at model resolution
  save_predictions: false  # disparities.npy (N x H x W, fraction of width, split order)
  snippet_length: 3     # odometry: 3 (paper's Table 3) or 5 (SfMLearner / monodepth2)
  stereo_baseline: 0.54 # KITTI 2015: monodepth's fixed baseline (m); null = each image's calibration
  batch_size: 8
  num_workers: 2
  device: auto          # auto | cpu | cuda
  gt_cache_dir: ${paths.data_dir}/gt_cache   # Eigen GT cached per split file and GT mode; null = no cache
  method: ours          # our row's label in metrics.md

hydra:
  run:
    dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}
  sweep:
    dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d}_${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false

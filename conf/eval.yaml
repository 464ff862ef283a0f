# python eval.py ckpt_path=PATH [data=kitti_eigen data.root=DIR] [eval=eigen|kitti_stereo|odometry|stereo_folder] [eval.KEY=VALUE] [KEY=VALUE]
#
#   python eval.py ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt          # the data it was trained on
#   python eval.py ckpt_path=C data=kitti_eigen data.root=/data/kitti_raw         # Table 1, 80 m
#   python eval.py ckpt_path=C data=kitti_eigen data.root=D eval.max_depth=50     # Table 1, 50 m
#   python eval.py ckpt_path=C data=kitti_stereo data.root=/data/kitti_2015 eval=kitti_stereo      # Table 2
#   python eval.py ckpt_path=C data=kitti_odometry data.root=/data/odometry eval=odometry         # Table 3
#
# `eval_schema` (undemon.config.EvalRunConfig) comes first and each conf/eval/<protocol>.yaml brings its
# protocol's schema: a misspelt key (eval.typo=1), or a key of another protocol, fails at composition.
# Without `data=`, the data config stored in the checkpoint is used (the data it was trained on);
# `data=<group>` (conf/data/) names other data. Its test split is evaluated unless `split` is set.
# Synthetic data switches to the protocol's dataset (raw / kitti_stereo / odometry tree). Writes
# eval_metrics.json, per_image.csv, metrics.md (+ disparities.npy, trajectories) into the run directory
# below. The protocol's keys: eval.KEY (undemon.config.PROTOCOLS); how the nets run and what is written
# (device, backend, precision, batch_size, num_workers, method, save_predictions, gt_cache_dir):
# top-level keys (undemon.config.EvalRuntimeConfig).
defaults:
  - eval_schema
  - _self_
  - data: null
  - paths: default
  - eval: eigen

task_name: eval
ckpt_path: ???        # a checkpoint written by train.py
split: null           # a split file overriding the data config's test split

hydra:
  run:
    dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}
  sweep:
    dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d}_${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    # Only eval.py's own groups (the conf/ folder is shared with train.py).
    template: |
      python eval.py ckpt_path=CKPT [group=option ...] [key=value ...]: evaluate a checkpoint.

      == Configuration groups ==
      ${undemon_config_groups:data,eval,paths}
      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG
      ${hydra.help.footer}

# Eigen split depth (paper Table 1): monodepth's protocol — Velodyne LiDAR-x GT, Garg crop, 80 m cap
# (eval.max_depth=50 for the second part), calibration focal and baseline, no median scaling. Its keys
# and their defaults: undemon.config.EigenConfig; training validation reads the same depth keys.
defaults:
  - /schema/eval/eigen@_here_

# Eigen split depth (paper Table 1): monodepth's protocol — Velodyne LiDAR-x GT, Garg crop, 80 m cap
# (eval.max_depth=50 for the second part), calibration focal and baseline, no median scaling.
protocol: eigen
crop: garg
gt_source: lidar_x
max_depth: 80.0
median_scaling: false

# @package _global_
# Deprecated name of experiment=kitti_odometry (follows data=kitti_odom).
defaults:
  - kitti_odometry

# Deprecated name of data=kitti_odometry (kept so that existing scripts keep working).
defaults:
  - kitti_odometry

# The synthetic world's odometry sequences (<root>/odometry, KITTI odometry layout with poses): PoseNet is
# validated and tested on snippet pose errors. Null splits: the world's lists (train_files.txt,
# val_files.txt, test_files_09.txt; the `tiny` preset has only the test list, so name the others).
defaults:
  - synthetic
  - _self_

dataset:
  _target_: undemon.data.datasets.KittiOdometryDataset

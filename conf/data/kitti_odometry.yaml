# KITTI odometry (sequences/XX, poses/XX.txt); val/test = sequence 09 snippets (shipped list). Training
# needs `data.train_split=<list of sequences 00-08 frames>`, since no such list is shipped.
dataset:
  _target_: undemon.data.datasets.KittiOdometryDataset
  image_ext: auto
root: ${paths.data_dir}/kitti_odometry
val_split: pkg://odometry/test_files_09.txt
test_split: pkg://odometry/test_files_09.txt

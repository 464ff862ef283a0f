# KITTI raw, Eigen split: train/val = shipped eigen_full lists, test = the 697 Eigen test images with
# Velodyne ground truth. `root` holds the raw drives (<root>/2011_09_26/...). Validation and test score
# depth against the dataset's `gt_source` with the keys of `eval` (undemon.config.DepthProtocolConfig).
dataset:
  _target_: undemon.data.datasets.KittiRawDataset
  gt_source: lidar_x   # lidar_x (the protocol) | camera_z | dense (proj_depth/groundtruth) | none
  image_ext: auto      # png | jpg | auto (whichever exists, PNG first)
root: ${paths.data_dir}/kitti_raw
train_split: pkg://eigen_full/train_files.txt
val_split: pkg://eigen_full/val_files.txt
test_split: pkg://eigen/test_files.txt

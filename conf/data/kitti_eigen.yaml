# KITTI raw, Eigen split: train/val = shipped eigen_full lists, test = the 697 Eigen test images with
# Velodyne ground truth. `root` holds the raw drives (<root>/2011_09_26/...).
root: ${paths.data_dir}/kitti_raw
mode: raw
train_split: pkg://eigen_full/train_files.txt
val_split: pkg://eigen_full/val_files.txt
test_split: pkg://eigen/test_files.txt
height: 256
width: 512
num_frames: 3
gt_source: lidar_x
image_ext: auto
batch_size: 4
num_workers: 4
synthetic: null

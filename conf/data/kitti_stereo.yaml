# KITTI 2015 stereo split (200 images with disparity ground truth) for validation/test. The paper trains
# its stereo-split model on KITTI raw; this dataset has no training list of its own, so training needs
# `data.train_split=<list in the 2015 layout>` (evaluation of a raw-trained model: eval.py).
dataset:
  _target_: undemon.data.datasets.KittiStereo2015Dataset
  image_ext: auto
root: ${paths.data_dir}/kitti_stereo_2015
val_split: pkg://kitti_stereo/test_files.txt
test_split: pkg://kitti_stereo/test_files.txt

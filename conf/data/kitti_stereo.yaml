# KITTI 2015 stereo split (200 images with disparity ground truth) for validation/test. The paper trains
# its stereo-split model on KITTI raw; this data mode has no training list of its own, so training
# needs `data.train_split=<list in the 2015 layout>` (evaluation of a raw-trained model: eval.py).
root: ${paths.data_dir}/kitti_stereo_2015
mode: kitti_stereo
train_split: null
val_split: pkg://kitti_stereo/test_files.txt
test_split: pkg://kitti_stereo/test_files.txt
height: 256
width: 512
num_frames: 1
image_ext: auto
batch_size: 4
num_workers: 4
synthetic: null

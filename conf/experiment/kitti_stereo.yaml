# @package _global_
# The recipe of data=kitti_stereo: stereo pairs (KITTI 2015 has no temporal training list), UnDEMoN v1's
# batch (the paper states none), otherwise the schema's defaults, which are the paper's. Picked by
# conf/train.yaml for this data group.
data:
  num_frames: 1
  batch_size: 4

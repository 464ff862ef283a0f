# @package _global_
# The recipe of data=kitti_odometry: the schema's defaults, which are the paper's, with UnDEMoN v1's batch
# (the paper states none); experiment=paper_kitti adds its seed and the GPU trainer. Picked by
# conf/train.yaml for this data group.
data:
  batch_size: 4

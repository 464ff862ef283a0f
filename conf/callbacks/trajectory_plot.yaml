# @package callbacks
# Runs on data with pose ground truth (data=synthetic_odometry, kitti_odometry): after every validation, the chained trajectory of the validation
# frames against the ground truth, top-down, as the TensorBoard image <tag_prefix>/<sequence>. Does
# nothing on depth data, without a PoseNet or without a TensorBoard logger.
trajectory_plot:
  _target_: undemon.callbacks.TrajectoryPlot
  tag_prefix: val_trajectory
  size: 480

# Odometry ATE (paper Table 3): 3-frame snippets (eval.snippet_length=5 for SfMLearner / monodepth2),
# scale-aligned and metric ATE plus rotation error; trajectories (TUM + KITTI) and a PNG per sequence.
# Its keys and their defaults: undemon.config.OdometryConfig.
defaults:
  - /schema/eval/odometry@_here_

# Odometry ATE (paper Table 3): 3-frame snippets (eval.snippet_length=5 for SfMLearner / monodepth2),
# scale-aligned and metric ATE plus rotation error; trajectories (TUM + KITTI) and a PNG per sequence.
protocol: odometry
snippet_length: 3

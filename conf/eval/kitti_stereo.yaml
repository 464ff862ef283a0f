# KITTI 2015 stereo split (paper Table 2): disp_noc_0 GT, D1-all + depth errors, calibration focal
# (= monodepth's width->focal table on real KITTI) and monodepth's fixed 0.54 m baseline, 80 m clamp; no
# crop, no median scaling. Its keys and their defaults: undemon.config.KittiStereoConfig.
defaults:
  - /schema/eval/kitti_stereo@_here_

# KITTI 2015 stereo split (paper Table 2): disp_noc_0 GT, D1-all + depth errors, calibration focal
# (= monodepth's width->focal table on real KITTI) and monodepth's fixed 0.54 m baseline, 80 m clamp.
protocol: kitti_stereo
max_depth: 80.0
stereo_baseline: 0.54

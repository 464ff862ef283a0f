# Your own stereo folder with ground-truth disparity (disp/, px, 0 or inf = unknown): EPE, bad-1/2/3 px
# (Middlebury: error > k px) and KITTI's D1 (error >= 3 px and >= 5 %), in pixels at the GT's native
# size, per image and averaged; every pair with a disp/ file, or the pairs of `split`. With
# data=stereo_folder. Its keys: undemon.config.StereoFolderConfig.
defaults:
  - /schema/eval/stereo_folder@_here_

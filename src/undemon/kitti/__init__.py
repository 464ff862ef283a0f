"""KITTI file formats, and nothing else: no torch Dataset, no Lightning.

* :mod:`undemon.kitti.calib` — calibration files (read and write), rectified stereo calibration;
* :mod:`undemon.kitti.splits` — split lists (parse, write, ``pkg://`` shipped lists);
* :mod:`undemon.kitti.files` — images, 16-bit ground-truth PNGs, Velodyne scans, poses, timestamps, each
  reader beside its writer;
* :mod:`undemon.kitti.layout` — every path of the raw, KITTI 2015 and odometry trees;
* :mod:`undemon.kitti.lidar` — ground-truth depth from LiDAR scans (the reference protocol) and its cache.

The datasets (:mod:`undemon.data`), the evaluation (:mod:`undemon.eval`) and the synthetic world import
these modules; nothing here imports back up.
"""

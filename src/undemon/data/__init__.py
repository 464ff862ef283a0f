"""Data: the datasets over the KITTI trees and your own stereo folders, augmentation and the DataModule.

The KITTI file formats themselves are :mod:`undemon.kitti`'s, the synthetic world :mod:`undemon.synth`'s.
Submodules are not imported here, so using the datasets does not import Lightning (the DataModule does).
"""

"""Data: the data contract every dataset meets (:mod:`undemon.data.base`), the datasets over the KITTI
trees and your own stereo folders, augmentation, and the DataModule that builds whichever dataset the
config names.

The KITTI file formats themselves are :mod:`undemon.kitti`'s, the synthetic world :mod:`undemon.synth`'s.
Submodules are not imported here, so using the datasets does not import Lightning (the DataModule does).
"""

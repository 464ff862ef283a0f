"""Data: the data contract every dataset meets (:mod:`undemon.data.base`), the datasets over the KITTI
trees and your own stereo folders, augmentation, the DataModule that builds whichever dataset the config
names, and the synthetic world (a generator that writes the real KITTI formats).

The KITTI file formats themselves are :mod:`undemon.kitti`'s. Submodules are not imported here, so using
the datasets does not import Lightning (the DataModule does).
"""

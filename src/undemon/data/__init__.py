"""Data: KITTI readers and datasets, the stereo-folder dataset, augmentation and the DataModule.

``KittiDataModule``/``DataConfig`` are loaded on first access so that importing the readers (as the
evaluation code does) does not import Lightning.
"""

from __future__ import annotations

from typing import Any

from undemon.data.augment import AugmentConfig, Augmenter, AugmentParams
from undemon.data.kitti import (
    KittiOdometryDataset,
    KittiRawDataset,
    KittiStereo2015Dataset,
    KittiStereoDataset,
    RawCalib,
    SplitEntry,
    collate,
    load_image,
    load_odometry_calib,
    load_raw_calib,
    load_velodyne,
    parse_split_file,
    read_calib_file,
    read_uint16_png,
)
from undemon.data.stereo_folder import StereoFolderDataset

_LAZY = {"KittiDataModule", "DataConfig", "SyntheticConfig", "intrinsics_from_camera_info"}

__all__ = [
    "AugmentConfig",
    "AugmentParams",
    "Augmenter",
    "DataConfig",
    "KittiDataModule",
    "KittiOdometryDataset",
    "KittiRawDataset",
    "KittiStereo2015Dataset",
    "KittiStereoDataset",
    "RawCalib",
    "SplitEntry",
    "StereoFolderDataset",
    "SyntheticConfig",
    "collate",
    "intrinsics_from_camera_info",
    "load_image",
    "load_odometry_calib",
    "load_raw_calib",
    "load_velodyne",
    "parse_split_file",
    "read_calib_file",
    "read_uint16_png",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from undemon.data import datamodule

        return getattr(datamodule, name)
    raise AttributeError(f"module 'undemon.data' has no attribute {name!r}")

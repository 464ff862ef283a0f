"""Reference implementations written plainly, as the published recipes read: the oracles that the
optimised product code is tested against (and that ``benchmarks/`` times it against). Not product code:
nothing in ``src/`` imports this module."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from undemon.errors import DataError
from undemon.kitti.calib import load_raw_calib
from undemon.kitti.files import load_velodyne
from undemon.kitti.layout import VELO_TO_CAM


def reference_depth_map(
    calib_dir: str | Path,
    velo_path: str | Path,
    cam: int = 2,
    vel_depth: bool = True,
    image_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """:func:`generate_depth_map`'s recipe written plainly, as the reference code reads: homogeneous
    points times the 3x4 projection, ``round - 1``, the in-image filter, ``np.minimum.at`` over
    ``(row, col)`` into a float64 map: the oracle :func:`undemon.kitti.lidar.generate_depth_map` is tested
    and benchmarked against."""
    calib = load_raw_calib(calib_dir)
    if calib.Tr_velo_to_cam is None:
        raise DataError(Path(calib_dir) / VELO_TO_CAM, "LiDAR calibration not found")
    velo_to_im = (calib.projection(cam) @ calib.R_rect_00 @ calib.Tr_velo_to_cam)[:3]
    if image_shape is None:
        if calib.image_size is None:
            raise DataError(calib.path, "no S_rect_02 to take the image size from")
        image_shape = calib.image_size
    height, width = image_shape
    velo = np.asarray(load_velodyne(velo_path), dtype=np.float64)
    velo = velo[velo[:, 0] >= 0]
    velo[:, 3] = 1.0
    projected = velo @ velo_to_im.T
    u = np.round(projected[:, 0] / projected[:, 2]) - 1
    v = np.round(projected[:, 1] / projected[:, 2]) - 1
    depth = velo[:, 0] if vel_depth else projected[:, 2]
    inside = (u >= 0) & (v >= 0) & (u < width) & (v < height)
    depth_map = np.full((height, width), np.inf)
    np.minimum.at(depth_map, (v[inside].astype(np.int64), u[inside].astype(np.int64)), depth[inside])
    depth_map[np.isinf(depth_map) | (depth_map < 0)] = 0.0
    return depth_map.astype(np.float32)

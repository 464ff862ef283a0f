"""Ground-truth depth from KITTI raw drives: the reference protocol's LiDAR projection, the dense depth
maps, and a per-split cache (docs/evaluation_protocol.md §1.1; section numbers refer to it).

Ground-truth sources (``gt_source`` in the data and eval configs):

* ``lidar_x``: the protocol's Velodyne ground truth (LiDAR-x depth, round−1 pixels, minimum over
  duplicates) — what every published Eigen-split number uses;
* ``camera_z``: the same scan with the camera's depth (the third row of the projection);
* ``dense``: the depth-benchmark map ``proj_depth/groundtruth`` (uint16, metres·256).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from undemon.errors import DataError
from undemon.io import atomic_open
from undemon.kitti.calib import load_raw_calib
from undemon.kitti.files import load_velodyne, read_uint16_png
from undemon.kitti.layout import VELO_TO_CAM, RawLayout, drive_date
from undemon.kitti.splits import SplitEntry

GT_SOURCES: tuple[str, ...] = ("lidar_x", "camera_z", "dense")

# Bump when the ground-truth recipe changes, so that cached ground truth is regenerated.
_GT_CACHE_VERSION = "1"


def generate_depth_map(
    calib_dir: str | Path,
    velo_path: str | Path,
    cam: int = 2,
    vel_depth: bool = True,
    image_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Sparse ground-truth depth ``[H, W]`` (float32, 0 = none) from one Velodyne scan (§1.1).

    Args:
        calib_dir: the date folder holding ``calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt``.
        velo_path: ``velodyne_points/data/%010d.bin`` (float32 x, y, z, reflectance).
        cam: rectified camera to project into (2 = left colour, 3 = right colour).
        vel_depth: True (the reference's default, used for every published table) stores the LiDAR x
            coordinate, i.e. depth measured from the LiDAR, ≈0.27 m further than the camera; False stores
            the camera depth (third row of ``P_rect·R_rect·Tr``).
        image_shape: ``(H, W)``; by default ``S_rect_02`` reversed (as monodepth2; equals the image_02
            size that MD1 reads from the image file).

    Recipe: points with LiDAR x >= 0; pixel = ``round(u) - 1``, ``round(v) - 1`` (numpy's round-half-even,
    as the reference; the -1 reproduces KITTI's 1-based devkit); points inside the image; several points
    on one pixel keep the smallest depth; negative depths become 0. The reference finds duplicates via the
    linear index ``row·(W-1) + col - 1``, which also merges pixel ``(r, 0)`` with ``(r-1, W-1)``; we take
    the true per-pixel minimum. The two differ only in the first and last columns, which both crops
    exclude, so cropped metrics are identical.
    """
    calib = load_raw_calib(calib_dir)
    if calib.Tr_velo_to_cam is None:
        raise DataError(Path(calib_dir) / VELO_TO_CAM, "LiDAR calibration not found")
    velo_to_image = calib.projection(cam) @ calib.R_rect_00 @ calib.Tr_velo_to_cam
    if image_shape is None:
        if calib.image_size is None:
            raise DataError(calib.path, "no S_rect_02 to take the image size from")
        image_shape = calib.image_size
    height, width = image_shape

    points = np.asarray(load_velodyne(velo_path), dtype=np.float64)
    points = points[points[:, 0] >= 0]
    # einsum rather than a BLAS matmul: a 3x4 product over 1e5 points is memory-bound, and BLAS threads
    # only add overhead (much slower on a busy machine).
    projected = np.einsum("ij,nj->ni", velo_to_image[:, :3], points[:, :3]) + velo_to_image[:, 3]
    u = np.round(projected[:, 0] / projected[:, 2]) - 1
    v = np.round(projected[:, 1] / projected[:, 2]) - 1
    depth = points[:, 0] if vel_depth else projected[:, 2]
    inside = (u >= 0) & (v >= 0) & (u < width) & (v < height)

    depth_map = np.full((height, width), np.inf)
    np.minimum.at(depth_map, (v[inside].astype(np.int64), u[inside].astype(np.int64)), depth[inside])
    depth_map[np.isinf(depth_map) | (depth_map < 0)] = 0.0
    return depth_map.astype(np.float32)


@dataclass(frozen=True)
class GtLocation:
    """Where one raw-split frame's ground truth lives (no image is read to build it)."""

    calib_dir: Path
    velo_path: Path
    dense_path: Path
    cam: int = 2

    @classmethod
    def from_entry(cls, raw_root: str | Path, entry: SplitEntry) -> GtLocation:
        """For a raw split line ``<date>/<drive>_sync <frame> <l|r>`` of a tree rooted at ``raw_root``."""
        if entry.kind != "raw":
            raise ValueError(f"ground truth from LiDAR needs a raw split entry, got a {entry.kind} entry")
        layout = RawLayout(Path(raw_root))
        return cls(
            calib_dir=layout.date_dir(drive_date(entry.folder)),
            velo_path=layout.velodyne(entry.folder, entry.frame),
            dense_path=layout.dense_depth(entry.folder, entry.cam, entry.frame),
            cam=entry.cam,
        )


def ground_truth_depth(
    source: GtLocation, gt_source: str = "lidar_x", image_shape: tuple[int, int] | None = None
) -> np.ndarray:
    """GT depth ``[H, W]`` float32 of one frame (0 = none) from one of :data:`GT_SOURCES`.

    ``image_shape`` is the LiDAR map's ``(H, W)`` (default: the calibration's ``S_rect_02``); a dense map
    has the size it was stored at.
    """
    if gt_source in ("lidar_x", "camera_z"):
        return generate_depth_map(
            source.calib_dir,
            source.velo_path,
            cam=source.cam,
            vel_depth=gt_source == "lidar_x",
            image_shape=image_shape,
        )
    if gt_source == "dense":
        return read_uint16_png(source.dense_path)
    raise ValueError(f"gt_source must be one of {GT_SOURCES}, got {gt_source!r}")


def save_gt_depths(path: str | Path, depths: Sequence[np.ndarray]) -> None:
    """Write ground-truth maps of possibly different sizes to ``path`` atomically.

    Same layout as monodepth2's ``gt_depths.npz``: key ``data``, an object array of float32 maps (shapes
    differ per date, and numpy no longer builds ragged arrays implicitly).
    """
    ragged = np.empty(len(depths), dtype=object)
    for i, depth in enumerate(depths):
        ragged[i] = np.asarray(depth, dtype=np.float32)
    with atomic_open(path) as handle:
        np.savez_compressed(handle, data=ragged)


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """Read a file written by :func:`save_gt_depths` (or monodepth2's ``gt_depths.npz``).

    ``allow_pickle`` is required for the object array; only load files you (or this tool) produced.
    """
    try:
        with np.load(path, allow_pickle=True, fix_imports=True, encoding="latin1") as archive:
            data = archive["data"]
    except (OSError, ValueError, KeyError, EOFError) as err:
        raise DataError(path, f"not a ground-truth depth archive with key 'data' ({err})") from err
    return [np.asarray(depth, dtype=np.float32) for depth in data]


def export_gt_depths(
    sources: Iterable[GtLocation], out_path: str | Path, gt_source: str = "lidar_x"
) -> list[np.ndarray]:
    """Compute the ground truth of every source (in order) and save it to ``out_path``; returns it."""
    depths = [ground_truth_depth(source, gt_source) for source in sources]
    save_gt_depths(out_path, depths)
    return depths


def gt_cache_path(
    cache_dir: str | Path, split_file: str | Path, data_root: str | Path, gt_source: str
) -> Path:
    """Cache file for one (split file content, data root, GT mode): editing the split, pointing at another
    tree or changing the mode gives another file, so stale ground truth is never reused."""
    digest = hashlib.sha256()
    digest.update(Path(split_file).read_bytes())
    for part in (str(Path(data_root).resolve()), gt_source, _GT_CACHE_VERSION):
        digest.update(b"\0" + part.encode())
    return Path(cache_dir) / f"gt_depths_{Path(split_file).stem}_{gt_source}_{digest.hexdigest()[:16]}.npz"


def cached_gt_depths(
    sources: Sequence[GtLocation], cache_path: str | Path, gt_source: str
) -> list[np.ndarray]:
    """Ground truth from ``cache_path`` if present, else computed with :func:`export_gt_depths` there."""
    cache_path = Path(cache_path)
    if cache_path.is_file():
        depths = load_gt_depths(cache_path)
        if len(depths) == len(sources):
            return depths
    return export_gt_depths(sources, cache_path, gt_source)


# --------------------------------------------------------------------------------------------------
# "Train set mean" baseline (Table 1, first row)

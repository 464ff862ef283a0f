"""Ground-truth depth from KITTI raw drives: the reference protocol's LiDAR projection, the dense depth
maps, and a per-split cache (docs/evaluation_protocol.md §1.1; section numbers refer to it).

Ground-truth sources (``gt_source`` in the data and eval configs):

* ``lidar_x``: the protocol's Velodyne ground truth (LiDAR-x depth, round−1 pixels, minimum over
  duplicates) — what every published Eigen-split number uses;
* ``camera_z``: the same scan with the camera's depth (the third row of the projection);
* ``dense``: the depth-benchmark map ``proj_depth/groundtruth`` (uint16, metres·256).
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from undemon.errors import DataError
from undemon.io import atomic_open
from undemon.kitti.calib import load_raw_calib
from undemon.kitti.files import load_velodyne, read_uint16_png
from undemon.kitti.layout import CAM_TO_CAM, VELO_TO_CAM, RawLayout, drive_date
from undemon.kitti.splits import SplitEntry

GT_SOURCES: tuple[str, ...] = ("lidar_x", "camera_z", "dense")

# Bump when the ground-truth recipe changes, so that cached ground truth is regenerated.
_GT_CACHE_VERSION = "2"


def _stamp(path: Path) -> tuple[int, int] | None:
    """``(mtime_ns, size)`` of a file, or None when it does not exist (part of the calibration cache key)."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=64)
def _cached_velo_to_image(
    calib_dir: Path, cam: int, stamps: tuple[tuple[int, int] | None, ...]
) -> tuple[np.ndarray, tuple[int, int] | None]:
    """``(P_rect·R_rect·Tr_velo_to_cam (3,4), S_rect_02 (H, W) or None)`` of a date folder; cached by the
    files' ``(mtime, size)`` (``stamps``), so an edited calibration is read again."""
    calib = load_raw_calib(calib_dir)
    if calib.Tr_velo_to_cam is None:
        raise DataError(calib_dir / VELO_TO_CAM, "LiDAR calibration not found")
    matrix = calib.projection(cam) @ calib.R_rect_00 @ calib.Tr_velo_to_cam
    matrix.setflags(write=False)  # shared between calls
    return matrix[:3], calib.image_size


def velo_to_image(calib_dir: str | Path, cam: int = 2) -> tuple[np.ndarray, tuple[int, int] | None]:
    """The LiDAR -> image projection ``P_rect_0cam · R_rect_00 · Tr_velo_to_cam`` ``(3,4)`` (read-only) and
    ``S_rect_02`` as ``(H, W)`` (None without it) of a raw date folder, parsed once per date.

    Raises:
        DataError: a missing or malformed calibration file (naming it).
    """
    calib_dir = Path(calib_dir)
    stamps = (_stamp(calib_dir / CAM_TO_CAM), _stamp(calib_dir / VELO_TO_CAM))
    return _cached_velo_to_image(calib_dir, cam, stamps)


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

    The same maps as the recipe written plainly (``reference_depth_map`` in ``tests/reference.py``, which
    the tests and benchmarks compare against), computed with less work: the calibration is parsed once
    per date, only the xyz columns of the points in front are converted to float64, the vertical
    coordinate is computed only for points inside the image's columns, and the minimum is taken on flat
    pixel indices into a float32 map (a per-pixel minimum commutes with the final float32 rounding, which
    is monotonic).
    """
    matrix, calib_size = velo_to_image(calib_dir, cam)
    if image_shape is None:
        if calib_size is None:
            raise DataError(Path(calib_dir) / CAM_TO_CAM, "no S_rect_02 to take the image size from")
        image_shape = calib_size
    height, width = image_shape

    points = load_velodyne(velo_path)
    points = np.compress(points[:, 0] >= 0, points, axis=0)  # one pass; boolean row indexing is slow
    x, y, z = (points[:, i].astype(np.float64) for i in range(3))
    (a, b, c, d), (e, f, g, h), (i, j, k, m) = matrix.tolist()
    w = i * x + j * y + k * z + m
    # round(u) - 1 in [0, W)  <=>  round(u) in [1, W]; a NaN or infinite u fails both comparisons.
    col = np.rint((a * x + b * y + c * z + d) / w)
    keep = np.flatnonzero((col >= 1) & (col <= width))
    row = np.rint((e * x[keep] + f * y[keep] + g * z[keep] + h) / w[keep])
    inside = (row >= 1) & (row <= height)
    keep = keep[inside]
    index = ((row[inside] - 1) * width + (col[keep] - 1)).astype(np.int64)
    depth = points[keep, 0] if vel_depth else w[keep].astype(np.float32)

    nearest = np.full(height * width, np.inf, dtype=np.float32)
    np.minimum.at(nearest, index, depth)
    values = nearest[index]
    values[np.isinf(values) | (values < 0)] = 0.0
    depth_map = np.zeros(height * width, dtype=np.float32)
    depth_map[index] = values
    return depth_map.reshape(height, width)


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
    """Write ground-truth maps of possibly different sizes to ``path`` atomically, sparsely.

    An uncompressed ``.npz`` of the non-zero pixels only (a LiDAR map is ~3 % filled, so this is smaller
    than monodepth2's compressed dense ``gt_depths.npz`` and written without zlib): ``shapes`` ``(N, 2)``
    int64, ``counts`` ``(N,)`` int64 (non-zero pixels per map), ``index`` int64 (row-major pixel
    indices, maps one after the other) and ``depth`` float32. No pickled objects, so it loads with
    ``allow_pickle=False``. :func:`load_gt_depths` reads it back (and monodepth2's files).
    """
    maps = [np.asarray(depth, dtype=np.float32) for depth in depths]
    for i, depth in enumerate(maps):
        if depth.ndim != 2:
            raise ValueError(f"ground-truth map {i}: expected [H, W], got shape {depth.shape}")
    flat_index = [np.flatnonzero(depth) for depth in maps]
    arrays = {
        "shapes": np.array([depth.shape for depth in maps], dtype=np.int64).reshape(-1, 2),
        "counts": np.array([len(i) for i in flat_index], dtype=np.int64),
        "index": np.concatenate([np.zeros(0, np.int64), *flat_index]),
        "depth": np.concatenate(
            [np.zeros(0, np.float32), *(d.ravel()[i] for d, i in zip(maps, flat_index, strict=True))]
        ),
    }
    with atomic_open(path) as handle:
        np.savez(handle, **arrays)


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """Read a file written by :func:`save_gt_depths`, or monodepth2's ``gt_depths.npz`` (key ``data``, an
    object array of dense maps).

    Reading monodepth2's layout needs ``allow_pickle`` for its object array; only load files you (or
    this tool) produced.

    Raises:
        DataError: not such an archive, or one whose arrays do not fit together (truncated or edited).
    """
    try:
        # Opened without pickle support: a file that is not an .npz archive is never unpickled.
        with np.load(path, allow_pickle=False) as archive:
            monodepth2 = "data" in archive.files
            if not monodepth2:
                shapes, counts = archive["shapes"], archive["counts"]
                index, depth = archive["index"], archive["depth"]
        if monodepth2:
            with np.load(path, allow_pickle=True, fix_imports=True, encoding="latin1") as archive:
                return [np.asarray(depth, dtype=np.float32) for depth in archive["data"]]
    except (OSError, ValueError, KeyError, EOFError) as err:
        raise DataError(
            path, f"not a ground-truth depth archive (keys shapes/counts/index/depth, or data) ({err})"
        ) from err
    sizes = shapes.prod(axis=1) if shapes.ndim == 2 and shapes.shape[1] == 2 else None
    if sizes is None or counts.shape != (len(shapes),) or len(index) != len(depth):
        raise DataError(path, "ground-truth archive arrays do not fit together (truncated or edited?)")
    if len(index) != int(counts.sum()):
        raise DataError(path, f"{len(index)} pixels stored but the counts add up to {int(counts.sum())}")
    out = []
    ends = np.cumsum(counts)
    for (height, width), size, end, count in zip(
        shapes.tolist(), sizes.tolist(), ends.tolist(), counts.tolist(), strict=True
    ):
        pixels = index[end - count : end]
        if len(pixels) and (pixels.min() < 0 or pixels.max() >= size):
            raise DataError(path, f"a pixel index lies outside its {height}x{width} map")
        dense = np.zeros(size, dtype=np.float32)
        dense[pixels] = depth[end - count : end]
        out.append(dense.reshape(height, width))
    return out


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

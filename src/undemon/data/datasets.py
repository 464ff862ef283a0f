"""Datasets over the KITTI trees: one split line -> a stereo pair (+ a temporal snippet) at network size.

The same code reads real KITTI and the synthetic world (which writes the real formats). Nothing is skipped
silently: a split line whose images, neighbours or ground truth cannot be found is an error naming the
file (and the split file's line), not a dropped sample. The file formats and paths are
:mod:`undemon.kitti`'s; this module turns them into tensors (see ``docs/design.md`` for the sample keys).

Conventions
-----------
* **Pixel coordinates**: pixel ``i`` covers ``[i - 0.5, i + 0.5)``, its centre is at ``i`` (the KITTI /
  OpenCV convention of ``P_rect``). Resizing by ``s = W_net / W_native`` with an area / bilinear
  ``align_corners=False`` filter maps a native column ``x`` to ``(x + 0.5)·s - 0.5``, hence
  ``fx' = fx·s`` and ``cx' = (cx + 0.5)·s - 0.5`` (same for y). See
  :func:`undemon.data.base.resize_intrinsics_pixel_centres`.
* **Sides**: a split line names camera 2 (``l``/``2``) or camera 3 (``r``/``3``). Every sample's ``left``
  is the image the line names. For a camera-3 line the pair is mirrored (``left = fliplr(image_3)``,
  ``right = fliplr(image_2)``, ``cx -> W - 1 - cx``): the mirror image of a rectified right view is a
  valid left view of the mirrored world, so the design's "right camera at +baseline" still holds.
* **Temporal neighbours**: ``num_frames = 2`` uses frame ``t+1``; odd ``n = 2k+1`` uses
  ``t-k … t-1, t+1 … t+k`` (``n = 3``: ``t-1, t+1``), always within the same drive / sequence.
* **Drive ends** (:mod:`undemon.kitti.frames`): each drive's frame range comes from one listing of its
  camera-2 image folder. A neighbour outside it (``t-1`` of a drive's first frame, ``t+1`` of its last)
  is filled with the target frame and flagged ``False`` in ``source_valid``, so the line is kept and that
  source adds no temporal loss term; a neighbour inside the range that is not on disk is an error naming
  the file. Each dataset logs once how many of its samples used this.
"""

from __future__ import annotations

import functools
import logging
from abc import abstractmethod
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from torch import Tensor

from undemon.data.base import StereoDataset, mirror_intrinsics, resize_intrinsics_pixel_centres
from undemon.errors import ConfigError, DataError
from undemon.kitti.calib import RawCalib, load_cam_to_cam_calib, load_odometry_calib, load_raw_calib
from undemon.kitti.files import (
    ImageExt,
    decode_rgb,
    read_image_size,
    read_poses,
    read_uint16_png,
    resolve_image,
    rgb_to_tensor,
)
from undemon.kitti.frames import (
    FrameRange,
    Snippet,
    list_frames,
    list_stereo_frames,
    snippet_sources,
    source_offsets,
)
from undemon.kitti.layout import STEREO_KEY_FRAME, OdometryLayout, RawLayout, StereoLayout, drive_date
from undemon.kitti.lidar import GT_SOURCES, GtLocation, ground_truth_depth
from undemon.kitti.splits import SplitEntry, parse_split_file

log = logging.getLogger(__name__)

#: Sample keys whose tensors differ in size between samples (native-resolution GT): collated as lists.
LIST_KEYS: frozenset[str] = frozenset({"gt_depth", "gt_disp"})


# --------------------------------------------------------------------------------------------------
# Snippets, the image cache and the datasets
# --------------------------------------------------------------------------------------------------


class ImageCache:
    """Decoded, resized images by path, least recently used first out, up to ``limit_mb`` (0 = off).

    Each loader worker holds its own cache (persistent workers keep it across epochs). A snippet dataset
    reads every frame up to six times per epoch (as target, source, left and right view); the synthetic
    world's few hundred frames at network size fit in tens of MB, so after the first epoch no PNG is
    decoded again. The cached tensors are handed out as they are: callers must not modify them in place
    (``flip`` and ``torch.stack`` copy).
    """

    def __init__(self, limit_mb: float = 0.0) -> None:
        if limit_mb < 0:
            raise ValueError(f"the image cache limit must be >= 0 MB, got {limit_mb}")
        self.limit = int(limit_mb * 2**20)
        self.bytes = 0
        self._items: OrderedDict[Path, tuple[tuple[int, int], Tensor]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, path: Path) -> tuple[tuple[int, int], Tensor] | None:
        item = self._items.get(path)
        if item is not None:
            self._items.move_to_end(path)
        return item

    def put(self, path: Path, native: tuple[int, int], tensor: Tensor) -> None:
        size = tensor.numel() * tensor.element_size()
        if size > self.limit:
            return
        while self.bytes + size > self.limit:
            _, (_, old) = self._items.popitem(last=False)
            self.bytes -= old.numel() * old.element_size()
        self._items[path] = (native, tensor)
        self.bytes += size


class KittiDataset(StereoDataset):
    """Shared logic of the KITTI datasets: one split line -> a stereo pair (+ temporal snippet).

    A sample is a dict of tensors (see :mod:`undemon.data.base` and ``docs/design.md``), at network
    resolution ``(H, W)``:

    ``left``, ``right`` (``3,H,W``); ``sources``, ``sources_right`` (``S,3,H,W``, only when
    ``num_frames > 1``, with ``source_valid`` (``S`` bool, ``False`` for a source filled at a drive
    end)); ``K`` (``3,3`` float32, intrinsics of ``left`` at ``(H, W)``); ``baseline``
    (``()`` float32, m); ``index`` (``()`` int64, position in the split file); ``native_size``
    (``(2,)`` int64, ``(H_n, W_n)`` of the source images); ``native_focal`` (``()`` float32, fx at native
    resolution). Subclasses add ground truth when ``with_gt`` is set.
    """

    #: The :attr:`SplitEntry.kind` this layout reads.
    kind: str = ""

    @classmethod
    def check_options(cls, options: Mapping[str, Any], prefix: str) -> None:
        super().check_options(options, prefix)
        if options.get("cache_mb", 0.0) < 0:
            raise ConfigError(f"{prefix}.cache_mb", f"a size in MB >= 0 expected, got {options['cache_mb']}")

    def __init__(
        self,
        root: str | Path,
        split_file: str | Path,
        height: int,
        width: int,
        num_frames: int = 1,
        image_ext: ImageExt = "auto",
        with_gt: bool = False,
        split_format: str | None = None,
        cache_mb: float = 0.0,
    ) -> None:
        self.root = Path(root)
        self.split_file = Path(split_file)
        self.size = (int(height), int(width))
        self.num_frames = num_frames
        self.offsets = source_offsets(num_frames)
        self.image_ext = image_ext
        self.with_gt = with_gt
        self.entries = parse_split_file(self.split_file, split_format)
        for entry in self.entries:
            if entry.kind != self.kind:
                raise DataError(
                    self.split_file,
                    f"a {type(self).__name__} needs {self.kind} entries, this line is a {entry.kind} entry",
                    line=entry.line,
                )
        self._calibs: dict[str, RawCalib] = {}
        self._image_cache = ImageCache(cache_mb)
        self._ranges: dict[object, FrameRange | None] = {}
        # One Snippet per line (None where the target frame itself is not in the listing: resolving the
        # target then raises the usual "image not found" naming the file).
        self.snippets: list[Snippet | None] = []
        self.boundary_samples = 0
        if self.offsets:
            for entry in self.entries:
                frame_range = self.frame_range(entry)
                snippet = None
                if frame_range is not None and entry.frame in frame_range:
                    snippet = snippet_sources(entry.frame, self.offsets, frame_range)
                    self.boundary_samples += snippet.at_boundary
                self.snippets.append(snippet)
            log.info(
                "%s (%s): %d of %d samples sit at a drive's first or last frame; their missing neighbours"
                " are filled with the target frame and add no temporal loss term (num_frames=%d)",
                type(self).__name__,
                self.split_file,
                self.boundary_samples,
                len(self.entries),
                self.num_frames,
            )

    def __len__(self) -> int:
        return len(self.entries)

    # ---- hooks for the concrete layouts -----------------------------------------------------------

    @abstractmethod
    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        """Path without extension of camera ``cam``'s image at frame ``entry.frame + offset``."""

    @abstractmethod
    def calib_key(self, entry: SplitEntry) -> str:
        """Entries with the same key share a calibration (read once, cached)."""

    @abstractmethod
    def range_key(self, entry: SplitEntry) -> object:
        """Entries with the same key share a frame range (a drive, a sequence, a multi-view sequence)."""

    @abstractmethod
    def list_range(self, entry: SplitEntry) -> FrameRange | None:
        """The frame range of ``entry``'s drive from one listing of its camera-2 images (``None`` when the
        folder is missing or empty)."""

    @abstractmethod
    def load_calib(self, entry: SplitEntry) -> RawCalib:
        """Read the calibration of ``entry`` from disk."""

    def ground_truth(
        self,
        entry: SplitEntry,
        calib: RawCalib,
        native_size: tuple[int, int],
        snippet: Snippet | None = None,
    ) -> dict[str, Tensor]:
        """GT tensors for this entry (already mirrored for camera-3 lines; ``snippet``: its sources, when
        the dataset reads snippets); empty by default."""
        return {}

    # ---- shared logic ------------------------------------------------------------------------------

    def calib(self, entry: SplitEntry) -> RawCalib:
        """The (cached) calibration of ``entry``."""
        key = self.calib_key(entry)
        if key not in self._calibs:
            self._calibs[key] = self.load_calib(entry)
        return self._calibs[key]

    def frame_range(self, entry: SplitEntry) -> FrameRange | None:
        """The (cached) frame range of ``entry``'s drive / sequence, ``None`` when nothing is listed."""
        key = self.range_key(entry)
        if key not in self._ranges:
            self._ranges[key] = self.list_range(entry)
        return self._ranges[key]

    def _resolve_target(self, entry: SplitEntry, cam: int) -> Path:
        """The target frame's image of camera ``cam``; a missing one is reported against the split line."""
        try:
            return resolve_image(self.image_stem(entry, cam, 0), self.image_ext)
        except DataError as err:
            raise DataError(err.path, f"{err.reason}; listed in {self.split_file}:{entry.line}") from None

    def _source_paths(self, index: int, cam: int) -> list[Path]:
        """Images of camera ``cam`` for each source of sample ``index`` (the target's where a source is
        filled at a drive end); a missing neighbour inside the drive is a DataError naming the file."""
        entry = self.entries[index]
        snippet = self.snippets[index]
        if snippet is None:
            # The target is not in the drive's listing: this names the missing target image.
            self._resolve_target(entry, cam)
            raise DataError(
                self.split_file, "the drive's image folder changed while reading", line=entry.line
            )
        paths = []
        for offset, valid in zip(self.offsets, snippet.valid, strict=True):
            if not valid:
                paths.append(self._resolve_target(entry, cam))
                continue
            try:
                paths.append(resolve_image(self.image_stem(entry, cam, offset), self.image_ext))
            except DataError as err:
                frame_range = self.frame_range(entry)
                assert frame_range is not None
                raise DataError(
                    self.split_file,
                    f"temporal neighbour t{offset:+d} of this line is missing ({err}); the drive's images"
                    f" span frames {frame_range.first}..{frame_range.last}, so num_frames="
                    f"{self.num_frames} needs this one: restore the file, remove the line from the split"
                    " or lower num_frames",
                    line=entry.line,
                ) from None
        return paths

    def check_files(self) -> None:
        """Resolve every image of every sample now (raises the first DataError) instead of mid-epoch."""
        for index, entry in enumerate(self.entries):
            self.calib(entry)
            for cam in (2, 3):
                self._resolve_target(entry, cam)
                if self.offsets:
                    self._source_paths(index, cam)

    def camera(self, index: int) -> tuple[np.ndarray, tuple[int, int], float]:
        """``(K at network resolution (3,3), native (H, W), baseline)`` of sample ``index``."""
        entry = self.entries[index]
        calib = self.calib(entry)
        native = self._native_size(self._resolve_target(entry, entry.cam), calib)
        return self._intrinsics(entry, calib, native), native, calib.baseline

    def gt_depth(self, index: int) -> Tensor | None:
        """Ground-truth depth ``H_n,W_n`` (metres, 0 = none) of sample ``index`` without decoding its
        images, or ``None`` when this layout / ``gt_source`` gives no depth (e.g. odometry)."""
        entry = self.entries[index]
        calib = self.calib(entry)
        native = self._native_size(self._resolve_target(entry, entry.cam), calib)
        return self.ground_truth(entry, calib, native).get("gt_depth")

    def _native_size(self, path: Path, calib: RawCalib) -> tuple[int, int]:
        native = read_image_size(path)
        if calib.image_size is not None and calib.image_size != native:
            raise DataError(
                path,
                f"image is {native[0]}x{native[1]} (HxW) but S_rect_02 in {calib.path} says "
                f"{calib.image_size[0]}x{calib.image_size[1]}",
            )
        return native

    def _intrinsics(self, entry: SplitEntry, calib: RawCalib, native: tuple[int, int]) -> np.ndarray:
        K = calib.intrinsics(entry.cam)
        if entry.cam == 3:
            K = mirror_intrinsics(K, native[1])
        return resize_intrinsics_pixel_centres(K, native, self.size)

    def _load_view(self, path: Path, native: tuple[int, int], mirror: bool) -> Tensor:
        cached = self._image_cache.get(path)
        if cached is None:
            pixels = decode_rgb(path)
            image_size = (pixels.shape[0], pixels.shape[1])
            tensor = rgb_to_tensor(pixels, self.size)
            self._image_cache.put(path, image_size, tensor)
        else:
            image_size, tensor = cached
        # The calibration and the rescaled K hold for one native size: a stray image of another size
        # (a different camera or a resized copy) must not be averaged in silently.
        if image_size != native:
            raise DataError(
                path,
                f"image is {image_size[0]}x{image_size[1]} (HxW), expected {native[0]}x{native[1]} like "
                "the other images of this sample",
            )
        return tensor.flip(-1) if mirror else tensor

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        entry = self.entries[index]
        calib = self.calib(entry)
        target, partner = entry.cam, 5 - entry.cam
        mirror = entry.cam == 3
        left_path = self._resolve_target(entry, target)
        native = self._native_size(left_path, calib)
        sample: dict[str, Tensor] = {
            "left": self._load_view(left_path, native, mirror),
            "right": self._load_view(self._resolve_target(entry, partner), native, mirror),
        }
        if self.offsets:
            snippet = self.snippets[index]
            sample["sources"] = torch.stack(
                [self._load_view(p, native, mirror) for p in self._source_paths(index, target)]
            )
            sample["sources_right"] = torch.stack(
                [self._load_view(p, native, mirror) for p in self._source_paths(index, partner)]
            )
            assert snippet is not None  # _source_paths raised otherwise
            sample["source_valid"] = torch.tensor(snippet.valid, dtype=torch.bool)
        sample["K"] = torch.from_numpy(self._intrinsics(entry, calib, native)).float()
        sample["baseline"] = torch.tensor(calib.baseline, dtype=torch.float32)
        sample["index"] = torch.tensor(index, dtype=torch.int64)
        sample["native_size"] = torch.tensor(native, dtype=torch.int64)
        sample["native_focal"] = torch.tensor(calib.projection(target)[0, 0], dtype=torch.float32)
        if self.with_gt:
            snippet = self.snippets[index] if self.offsets else None
            sample.update(self.ground_truth(entry, calib, native, snippet))
        return sample


def _gt_tensor(array: np.ndarray, path: Path, native: tuple[int, int], mirror: bool) -> Tensor:
    if array.shape != native:
        raise DataError(
            path, f"GT map is {array.shape[0]}x{array.shape[1]}, expected {native[0]}x{native[1]}"
        )
    tensor = torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))
    return tensor.flip(-1) if mirror else tensor


#: Ground truth of raw drives: a :data:`undemon.kitti.lidar.GT_SOURCES` entry, or none.
GtSource = Literal["lidar_x", "camera_z", "dense", "none"]


class KittiRawDataset(KittiDataset):
    """KITTI raw drives (Eigen-style splits): ``root/<date>/<date>_drive_XXXX_sync/image_0{2,3}/data``.

    Ground truth (``with_gt``), from ``gt_source``:

    * ``"lidar_x"``: the protocol's LiDAR depth (:func:`undemon.kitti.lidar.generate_depth_map`, LiDAR-x
      depth, round-1 pixels) from ``velodyne_points/data/%010d.bin`` and the date's calibration;
    * ``"camera_z"``: the same scan with the camera's depth;
    * ``"dense"``: the depth-benchmark map ``<drive>/proj_depth/groundtruth/image_0{2,3}/%010d.png``;
    * ``"none"``: no GT keys.

    GT keys: ``gt_depth`` (``H_n,W_n`` float32 metres, 0 = none) and ``gt_focal`` (``()``, px at native res).
    """

    kind = "raw"
    ground_truth_kinds = frozenset({"depth"})
    root_layout = "the KITTI raw root, holding <date>/<date>_drive_XXXX_sync/"
    synthetic_tree = "raw"
    synthetic_splits: ClassVar[Mapping[str, str | None]] = {
        stage: f"splits/{stage}_files.txt" for stage in ("train", "val", "test")
    }

    def __init__(
        self,
        root: str | Path,
        split_file: str | Path,
        height: int,
        width: int,
        num_frames: int = 1,
        image_ext: ImageExt = "auto",
        with_gt: bool = False,
        split_format: str | None = None,
        gt_source: GtSource = "lidar_x",
        cache_mb: float = 0.0,
    ) -> None:
        if gt_source not in (*GT_SOURCES, "none"):
            raise ValueError(f"gt_source must be one of {(*GT_SOURCES, 'none')}, got {gt_source!r}")
        self.gt_source = gt_source
        self.ground_truth_source = gt_source
        super().__init__(
            root, split_file, height, width, num_frames, image_ext, with_gt, split_format, cache_mb
        )

    @functools.cached_property
    def layout(self) -> RawLayout:
        return RawLayout(self.root)

    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        return self.layout.image_stem(entry.folder, cam, entry.frame + offset)

    def calib_key(self, entry: SplitEntry) -> str:
        return drive_date(entry.folder)

    def load_calib(self, entry: SplitEntry) -> RawCalib:
        return load_raw_calib(self.layout.date_dir(self.calib_key(entry)))

    def range_key(self, entry: SplitEntry) -> object:
        return entry.folder

    def list_range(self, entry: SplitEntry) -> FrameRange | None:
        frames = list_frames(self.layout.image_dir(entry.folder, 2))
        return FrameRange.of(frames) if frames else None

    def ground_truth(
        self,
        entry: SplitEntry,
        calib: RawCalib,
        native_size: tuple[int, int],
        snippet: Snippet | None = None,
    ) -> dict[str, Tensor]:
        if self.gt_source == "none":
            return {}
        location = GtLocation.from_entry(self.root, entry)
        path = location.dense_path if self.gt_source == "dense" else location.velo_path
        depth = ground_truth_depth(location, self.gt_source, image_shape=native_size)
        return {
            "gt_depth": _gt_tensor(depth, path, native_size, mirror=entry.cam == 3),
            "gt_focal": torch.tensor(calib.projection(entry.cam)[0, 0], dtype=torch.float32),
        }


class KittiStereo2015Dataset(KittiDataset):
    """KITTI 2015 stereo: ``root/training/image_{2,3}/NNNNNN_10.png`` with per-image calibration
    ``training/calib_cam_to_cam/NNNNNN.txt``.

    Temporal neighbours (``num_frames > 1``) are the multi-view frames ``NNNNNN_09``/``NNNNNN_11``.
    GT keys (``with_gt``): ``gt_disp`` (``H_n,W_n`` float32, px, from ``disp_noc_0``, 0 = invalid),
    ``gt_depth`` (``fx·baseline / gt_disp`` with the image's calibration, 0 where invalid), ``gt_focal``.
    """

    kind = "kitti_stereo"
    ground_truth_kinds = frozenset({"depth", "disparity"})
    root_layout = "the KITTI 2015 root, holding training/image_2, image_3, calib_cam_to_cam, disp_noc_0"
    synthetic_tree = "kitti_stereo"
    synthetic_splits: ClassVar[Mapping[str, str | None]] = {
        "train": None,
        "val": "test_files.txt",
        "test": "test_files.txt",
    }
    ground_truth_source = "disp_noc_0"

    @functools.cached_property
    def layout(self) -> StereoLayout:
        return StereoLayout(self.root)

    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        return self.layout.image_stem(entry.folder, cam, entry.frame, STEREO_KEY_FRAME + offset)

    def calib_key(self, entry: SplitEntry) -> str:
        return f"{entry.folder}/{entry.frame}"

    def load_calib(self, entry: SplitEntry) -> RawCalib:
        return load_cam_to_cam_calib(self.layout.calib(entry.folder, entry.frame))

    def range_key(self, entry: SplitEntry) -> object:
        return (entry.folder, entry.frame)

    def list_range(self, entry: SplitEntry) -> FrameRange | None:
        # One listing of image_2 per folder serves all 200 indices; offsets are relative to frame 10.
        if entry.folder not in self._stereo_listing:
            image_dir = self.layout.image_stem(entry.folder, 2, 0).parent
            self._stereo_listing[entry.folder] = list_stereo_frames(image_dir) or {}
        frames = self._stereo_listing[entry.folder].get(entry.frame)
        if not frames:
            return None
        frame_range = FrameRange.of(f - STEREO_KEY_FRAME for f in frames)
        # The line names the key frame (offset 0): express the range in offsets around it.
        return FrameRange(entry.frame + frame_range.first, entry.frame + frame_range.last)

    @functools.cached_property
    def _stereo_listing(self) -> dict[str, dict[int, set[int]]]:
        return {}

    def ground_truth(
        self,
        entry: SplitEntry,
        calib: RawCalib,
        native_size: tuple[int, int],
        snippet: Snippet | None = None,
    ) -> dict[str, Tensor]:
        if entry.cam != 2:
            raise DataError(self.split_file, "KITTI 2015 GT exists for the left image only", line=entry.line)
        path = self.layout.disparity(entry.folder, entry.frame)
        disp = _gt_tensor(read_uint16_png(path), path, native_size, mirror=False)
        focal = calib.focal
        depth = torch.where(disp > 0, focal * calib.baseline / disp.clamp_min(1e-6), torch.zeros_like(disp))
        return {"gt_disp": disp, "gt_depth": depth, "gt_focal": torch.tensor(focal, dtype=torch.float32)}


class KittiOdometryDataset(KittiDataset):
    """KITTI odometry: ``root/sequences/XX/image_{2,3}/%06d.png``, ``calib.txt``, ``root/poses/XX.txt``.

    GT key (``with_gt`` and ``num_frames > 1``): ``gt_poses`` (``S,4,4`` float32) = ``T_{target→source_i}``
    in the coordinates of the camera of ``left`` (the poses file is for cam 0; the fixed cam-0 -> cam-2/3
    offset from ``calib.txt`` is applied, and mirrored samples get ``M·T·M`` with ``M = diag(-1,1,1,1)``);
    the identity for a source filled at a sequence end (``source_valid`` False).
    """

    kind = "odometry"
    ground_truth_kinds = frozenset({"poses"})
    root_layout = "the KITTI odometry root, holding sequences/XX/ and poses/XX.txt"
    synthetic_tree = "odometry"
    synthetic_splits: ClassVar[Mapping[str, str | None]] = {
        "train": "train_files.txt",
        "val": "val_files.txt",
        "test": "test_files_09.txt",
    }
    ground_truth_source = "poses/XX.txt"

    @functools.cached_property
    def _poses(self) -> dict[str, np.ndarray]:
        """Per-instance cache of :meth:`poses` (created on first use, so no ``__init__`` of its own)."""
        return {}

    @functools.cached_property
    def layout(self) -> OdometryLayout:
        return OdometryLayout(self.root)

    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        return self.layout.image_stem(entry.folder, cam, entry.frame + offset)

    def calib_key(self, entry: SplitEntry) -> str:
        return entry.folder

    def load_calib(self, entry: SplitEntry) -> RawCalib:
        return load_odometry_calib(self.layout.sequence_dir(entry.folder))

    def range_key(self, entry: SplitEntry) -> object:
        return entry.folder

    def list_range(self, entry: SplitEntry) -> FrameRange | None:
        frames = list_frames(self.layout.image_stem(entry.folder, 2, 0).parent)
        return FrameRange.of(frames) if frames else None

    def poses(self, sequence: str) -> np.ndarray:
        """``(N,4,4)`` cam-0 poses of a sequence (cached)."""
        if sequence not in self._poses:
            self._poses[sequence] = read_poses(self.layout.poses(sequence))
        return self._poses[sequence]

    def ground_truth(
        self,
        entry: SplitEntry,
        calib: RawCalib,
        native_size: tuple[int, int],
        snippet: Snippet | None = None,
    ) -> dict[str, Tensor]:
        if not self.offsets:
            return {}
        poses = self.poses(entry.folder)
        pose_file = self.layout.poses(entry.folder)
        to_cam = calib.cam0_to_cam(entry.cam)
        mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
        relative = []
        valid = snippet.valid if snippet is not None else (True,) * len(self.offsets)
        for offset, real in zip(self.offsets, valid, strict=True):
            if not real:
                # A source filled at a sequence end is the target itself: the identity.
                relative.append(np.eye(4))
                continue
            t, s = entry.frame, entry.frame + offset
            if not (0 <= t < len(poses) and 0 <= s < len(poses)):
                raise DataError(pose_file, f"no pose for frame {max(t, s)} (file has {len(poses)} poses)")
            # cam0 poses map cam-i points to world: T_{t->s} = P_s⁻¹·P_t, then change to the image camera.
            rel = to_cam @ np.linalg.solve(poses[s], poses[t]) @ np.linalg.inv(to_cam)
            relative.append(mirror @ rel @ mirror if entry.cam == 3 else rel)
        return {"gt_poses": torch.from_numpy(np.stack(relative)).float()}


def collate(samples: Sequence[dict[str, Tensor]]) -> dict[str, Tensor | list[Tensor]]:
    """Stack sample tensors into a batch; native-resolution GT (:data:`LIST_KEYS`) stays a list.

    Raises:
        ValueError: samples with different keys (a dataset bug, not a data problem).
    """
    if not samples:
        raise ValueError("cannot collate an empty list of samples")
    keys = samples[0].keys()
    for sample in samples[1:]:
        if sample.keys() != keys:
            raise ValueError(f"samples have different keys: {sorted(keys)} vs {sorted(sample.keys())}")
    return {
        k: [s[k] for s in samples] if k in LIST_KEYS else torch.stack([s[k] for s in samples]) for k in keys
    }

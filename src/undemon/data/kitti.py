"""KITTI readers and datasets: calibration, split lists, images, LiDAR scans, GT maps, poses.

The same code reads real KITTI and the synthetic world (which writes the real formats), so every
function here validates its input and raises :class:`~undemon.errors.DataError` naming the file (and the
1-based line for text files) and what was expected. Nothing is skipped silently: a split line whose
images, neighbours or ground truth cannot be found is an error, not a dropped sample.

Conventions
-----------
* **Pixel coordinates**: pixel ``i`` covers ``[i - 0.5, i + 0.5)``, its centre is at ``i`` (the KITTI /
  OpenCV convention of ``P_rect``). Resizing by ``s = W_net / W_native`` with an area / bilinear
  ``align_corners=False`` filter maps a native column ``x`` to ``(x + 0.5)·s - 0.5``, hence
  ``fx' = fx·s`` and ``cx' = (cx + 0.5)·s - 0.5`` (same for y). See :func:`scale_intrinsics`.
* **Sides**: a split line names camera 2 (``l``/``2``) or camera 3 (``r``/``3``). Every sample's ``left``
  is the image the line names. For a camera-3 line the pair is mirrored (``left = fliplr(image_3)``,
  ``right = fliplr(image_2)``, ``cx -> W - 1 - cx``): the mirror image of a rectified right view is a
  valid left view of the mirrored world, so the design's "right camera at +baseline" still holds.
* **Temporal neighbours**: ``num_frames = 2`` uses frame ``t+1``; odd ``n = 2k+1`` uses
  ``t-k … t-1, t+1 … t+k`` (``n = 3``: ``t-1, t+1``), always within the same drive / sequence.
"""

from __future__ import annotations

import functools
import re
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError
from torch import Tensor
from torch.utils.data import Dataset

from undemon.errors import DataError

#: Split lists shipped with the package (copies of the monodepth / monodepth2 lists).
SHIPPED_SPLITS_DIR = Path(__file__).resolve().parent / "splits"

ImageExt = Literal["png", "jpg", "auto"]
IMAGE_EXTS: tuple[str, ...] = ("png", "jpg")
SPLIT_FORMATS: tuple[str, ...] = ("monodepth2", "odometry", "monodepth")
#: Sample keys whose tensors differ in size between samples (native-resolution GT): collated as lists.
LIST_KEYS: frozenset[str] = frozenset({"gt_depth", "gt_disp"})

# The KITTI devkit rule (also used by monodepth): a value made only of these characters is numeric.
_NUMERIC_CHARS = frozenset("0123456789.e+- \t")
_SIDES = {"l": 2, "2": 2, "r": 3, "3": 3}


# --------------------------------------------------------------------------------------------------
# Calibration
# --------------------------------------------------------------------------------------------------


def read_calib_file(path: str | Path) -> dict[str, np.ndarray | str]:
    """Parse a KITTI ``key: values`` calibration file.

    A value made only of ``0-9 . e + -`` and blanks becomes a float64 vector (shape ``(n,)``), any other
    value (e.g. ``calib_time: 09-Jan-2012 13:57:47``) stays a string. Blank lines are allowed.

    Raises:
        DataError: missing/unreadable file, a line without ``:``, an empty or repeated key, or numbers that
            do not parse (``1.2.3``); line-level errors carry the 1-based line number.
    """
    path = Path(path)
    text = _read_text(path, "calibration file")
    calib: dict[str, np.ndarray | str] = {}
    first_line: dict[str, int] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not key:
            raise DataError(path, f"expected 'key: values', got {line.strip()!r}", line=lineno)
        if key in calib:
            raise DataError(path, f"key {key!r} repeated (first at line {first_line[key]})", line=lineno)
        value = value.strip()
        if set(value) <= _NUMERIC_CHARS:
            try:
                calib[key] = np.array([float(v) for v in value.split()], dtype=np.float64)
            except ValueError:
                raise DataError(
                    path, f"key {key!r}: cannot parse numbers in {value!r}", line=lineno
                ) from None
        else:
            calib[key] = value
        first_line[key] = lineno
    return calib


def _require(calib: dict[str, np.ndarray | str], key: str, count: int, path: Path) -> np.ndarray:
    """The numeric value of ``key`` with exactly ``count`` entries, or a DataError naming the file."""
    if key not in calib:
        raise DataError(path, f"missing required key {key!r} ({count} numbers expected)")
    value = calib[key]
    if isinstance(value, str) or value.size != count:
        got = repr(value) if isinstance(value, str) else f"{value.size} numbers"
        raise DataError(path, f"key {key!r}: expected {count} numbers, got {got}")
    return value


def _rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a 3x3 rotation and a 3-vector translation."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


@dataclass(frozen=True)
class RawCalib:
    """Rectified stereo calibration of KITTI colour cameras 2 (left) and 3 (right).

    Attributes:
        P_rect_02, P_rect_03: ``(3,4)`` projection matrices (rectified cam-0 coordinates -> pixels).
        R_rect_00: ``(4,4)`` rectifying rotation padded with identity (identity for odometry, whose
            ``Tr`` already maps into rectified coordinates).
        Tr_velo_to_cam: ``(4,4)`` LiDAR -> camera-0 transform, ``None`` when the dataset has no LiDAR
            calibration (KITTI 2015 per-image calib).
        image_size: native ``(H, W)`` from ``S_rect_02`` when the file has it, else ``None``.
        path: the camera calibration file (for error messages).
    """

    P_rect_02: np.ndarray
    P_rect_03: np.ndarray
    R_rect_00: np.ndarray
    Tr_velo_to_cam: np.ndarray | None
    image_size: tuple[int, int] | None
    path: Path

    def projection(self, cam: int) -> np.ndarray:
        """``(3,4)`` projection matrix of camera 2 or 3."""
        if cam not in (2, 3):
            raise ValueError(f"cam must be 2 or 3, got {cam}")
        return self.P_rect_02 if cam == 2 else self.P_rect_03

    def intrinsics(self, cam: int = 2) -> np.ndarray:
        """``(3,3)`` intrinsics of camera 2 or 3 at native resolution."""
        return self.projection(cam)[:, :3].copy()

    @property
    def K(self) -> np.ndarray:
        """``(3,3)`` intrinsics of the left colour camera (cam 2) at native resolution."""
        return self.intrinsics(2)

    @property
    def focal(self) -> float:
        """Focal length of cam 2 in native pixels, ``P_rect_02[0,0]``."""
        return float(self.P_rect_02[0, 0])

    def camera_x(self, cam: int) -> float:
        """x position (m) of camera ``cam`` in rectified cam-0 coordinates: ``P[0,3] / -P[0,0]``."""
        P = self.projection(cam)
        return float(P[0, 3] / -P[0, 0])

    @property
    def baseline(self) -> float:
        """Stereo baseline in metres, ``b3 - b2`` (monodepth's calib baseline, ≈0.5327 m on 2011_09_26)."""
        return self.camera_x(3) - self.camera_x(2)

    def cam0_to_cam(self, cam: int) -> np.ndarray:
        """``(4,4)`` transform from rectified cam-0 coordinates to camera ``cam``'s coordinates.

        ``P_rect_0c = K_c·[I | t_c]`` so ``t_c = K_c⁻¹·P_rect_0c[:, 3]`` (a pure translation).
        """
        P = self.projection(cam)
        return _rigid(np.eye(3), np.linalg.solve(P[:, :3], P[:, 3]))


def load_cam_to_cam_calib(path: str | Path, velo_file: str | Path | None = None) -> RawCalib:
    """Read a ``calib_cam_to_cam.txt``-style file (raw per-date or KITTI-2015 per-image).

    Needs ``P_rect_02``, ``P_rect_03`` (12 numbers each) and ``R_rect_00`` (9); ``S_rect_02`` (W H) is
    used when present. ``velo_file`` (``calib_velo_to_cam.txt`` with ``R`` (9) and ``T`` (3)) is read
    when given.
    """
    path = Path(path)
    calib = read_calib_file(path)
    R_rect = np.eye(4)
    R_rect[:3, :3] = _require(calib, "R_rect_00", 9, path).reshape(3, 3)
    size = None
    if "S_rect_02" in calib:
        w, h = _require(calib, "S_rect_02", 2, path)
        size = (round(float(h)), round(float(w)))
    tr = None
    if velo_file is not None:
        velo_file = Path(velo_file)
        velo = read_calib_file(velo_file)
        tr = _rigid(_require(velo, "R", 9, velo_file).reshape(3, 3), _require(velo, "T", 3, velo_file))
    return RawCalib(
        P_rect_02=_require(calib, "P_rect_02", 12, path).reshape(3, 4),
        P_rect_03=_require(calib, "P_rect_03", 12, path).reshape(3, 4),
        R_rect_00=R_rect,
        Tr_velo_to_cam=tr,
        image_size=size,
        path=path,
    )


def load_raw_calib(date_dir: str | Path) -> RawCalib:
    """Calibration of one KITTI raw date folder (``<date>/calib_cam_to_cam.txt``).

    ``calib_velo_to_cam.txt`` is read when it exists; without it ``Tr_velo_to_cam`` is ``None`` and only
    LiDAR ground truth (which needs it) fails, with an error naming the missing file.
    """
    date_dir = Path(date_dir)
    velo = date_dir / "calib_velo_to_cam.txt"
    return load_cam_to_cam_calib(date_dir / "calib_cam_to_cam.txt", velo if velo.is_file() else None)


def load_odometry_calib(seq_dir: str | Path) -> RawCalib:
    """Calibration of one odometry sequence (``sequences/XX/calib.txt`` with ``P0..P3`` and ``Tr``).

    ``P2``/``P3`` become ``P_rect_02``/``P_rect_03``; ``Tr`` (LiDAR -> rectified cam 0) is optional.
    """
    path = Path(seq_dir) / "calib.txt"
    calib = read_calib_file(path)
    tr = None
    if "Tr" in calib:
        tr = np.eye(4)
        tr[:3, :] = _require(calib, "Tr", 12, path).reshape(3, 4)
    return RawCalib(
        P_rect_02=_require(calib, "P2", 12, path).reshape(3, 4),
        P_rect_03=_require(calib, "P3", 12, path).reshape(3, 4),
        R_rect_00=np.eye(4),
        Tr_velo_to_cam=tr,
        image_size=None,
        path=path,
    )


def scale_intrinsics(K: np.ndarray, native_size: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """Rescale ``(3,3)`` intrinsics from ``native_size`` to ``size`` (both ``(H, W)``).

    Pixel centres at integer coordinates and an area / ``align_corners=False`` resize give
    ``fx' = fx·W/W_n``, ``cx' = (cx + 0.5)·W/W_n - 0.5`` (and the same for y with H).
    """
    sy, sx = size[0] / native_size[0], size[1] / native_size[1]
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 0] *= sx
    out[0, 1] *= sx
    out[0, 2] = (out[0, 2] + 0.5) * sx - 0.5
    out[1, 1] *= sy
    out[1, 2] = (out[1, 2] + 0.5) * sy - 0.5
    return out


def mirror_intrinsics(K: np.ndarray, width: int) -> np.ndarray:
    """Intrinsics of the horizontally flipped image: ``x' = W - 1 - x`` gives ``cx' = W - 1 - cx``."""
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 2] = width - 1 - out[0, 2]
    return out


def read_poses(path: str | Path) -> np.ndarray:
    """Odometry GT poses (``poses/XX.txt``): ``(N,4,4)`` float64, pose of frame i in frame 0's camera.

    Raises:
        DataError: missing file, or a line without exactly 12 numbers (with its line number).
    """
    path = Path(path)
    text = _read_text(path, "pose file")
    poses = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            values = []
        if len(values) != 12:
            raise DataError(
                path, f"expected 12 numbers (3x4 pose, row-major), got {line.strip()!r}", line=lineno
            )
        pose = np.eye(4)
        pose[:3, :] = np.reshape(values, (3, 4))
        poses.append(pose)
    if not poses:
        raise DataError(path, "pose file is empty")
    return np.stack(poses)


# --------------------------------------------------------------------------------------------------
# Split lists
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplitEntry:
    """One line of a split list.

    Attributes:
        kind: ``"raw"`` (KITTI raw drive), ``"odometry"`` or ``"stereo2015"`` (KITTI 2015 ``training``).
        folder: raw ``"<date>/<date>_drive_XXXX_sync"``; odometry the two-digit sequence ``"09"``;
            KITTI 2015 the folder holding ``image_2`` (``"training"``).
        frame: raw/odometry frame number; KITTI 2015 image index (``000042_10`` -> 42).
        cam: 2 (``l``) or 3 (``r``), the camera the line names (the sample's ``left``).
        line: 1-based line number in the split file.
    """

    kind: Literal["raw", "odometry", "stereo2015"]
    folder: str
    frame: int
    cam: int
    line: int


_MD2_HELP = "'<date>/<drive>_sync <frame> <l|r|2|3>'"
_ODOM_HELP = "'<sequence int> <frame int> <l|r|2|3>'"
_MD1_HELP = (
    "'<left path> <right path>' with"
    " '<folder>/image_02/data/<frame>.<ext> <folder>/image_03/data/<frame>.<ext>'"
    " or '<folder>/image_2/<NNNNNN>_10.<ext> <folder>/image_3/<NNNNNN>_10.<ext>'"
)
_RAW_PATH = re.compile(r"^(?P<folder>.+)/image_0(?P<cam>[23])/data/(?P<frame>\d+)\.(?P<ext>png|jpg)$")
_S2015_PATH = re.compile(r"^(?P<folder>.+)/image_(?P<cam>[23])/(?P<frame>\d{6})_10\.(?P<ext>png|jpg)$")


def detect_split_format(first_line: str) -> str | None:
    """Guess the format from one line: 2 fields = monodepth, 3 with an integer first = odometry."""
    fields = first_line.split()
    if len(fields) == 2:
        return "monodepth"
    if len(fields) == 3:
        return "odometry" if fields[0].isdigit() else "monodepth2"
    return None


def _parse_int(text: str) -> int | None:
    return int(text) if text.isdigit() else None


def _parse_line(fields: list[str], fmt: str, lineno: int) -> SplitEntry | None:
    """The entry for one line's fields in format ``fmt``, or None when the fields do not fit it."""
    if fmt in ("monodepth2", "odometry"):
        if len(fields) != 3 or fields[2] not in _SIDES:
            return None
        frame = _parse_int(fields[1])
        if frame is None:
            return None
        if fmt == "odometry":
            seq = _parse_int(fields[0])
            if seq is None:
                return None
            return SplitEntry("odometry", f"{seq:02d}", frame, _SIDES[fields[2]], lineno)
        return SplitEntry("raw", fields[0], frame, _SIDES[fields[2]], lineno)
    if len(fields) != 2:
        return None
    for kind, pattern in (("raw", _RAW_PATH), ("stereo2015", _S2015_PATH)):
        left, right = pattern.match(fields[0]), pattern.match(fields[1])
        if left is None or right is None:
            continue
        pairs = left["folder"] == right["folder"] and left["frame"] == right["frame"]
        if not pairs or left["cam"] != "2" or right["cam"] != "3":
            return None
        return SplitEntry(kind, left["folder"], int(left["frame"]), 2, lineno)  # type: ignore[arg-type]
    return None


def parse_split_file(path: str | Path, format: str | None = None) -> list[SplitEntry]:
    """Parse a split list in the monodepth2, odometry or monodepth (left/right path pair) format.

    Args:
        path: the split file. Entries are relative to the dataset root.
        format: one of :data:`SPLIT_FORMATS`; ``None`` detects it from the first line. Every line must then
            be in that format.

    The extension written in monodepth lists (``.jpg``) is not binding: images are resolved with the
    dataset's ``image_ext``. A trailing newline is fine; blank lines elsewhere are errors.

    Raises:
        DataError: missing/empty file, blank line, or a line not in the expected format (file:line and the
            expected format in the message).
    """
    path = Path(path)
    if format is not None and format not in SPLIT_FORMATS:
        raise ValueError(f"format must be one of {SPLIT_FORMATS} or None, got {format!r}")
    lines = _read_text(path, "split file").splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise DataError(path, "split file is empty")
    fmt = format or detect_split_format(lines[0])
    if fmt is None:
        raise DataError(
            path,
            f"unknown split format: expected {_MD2_HELP}, {_ODOM_HELP} or {_MD1_HELP};"
            f" got {lines[0].strip()!r}",
            line=1,
        )
    helps = {"monodepth2": _MD2_HELP, "odometry": _ODOM_HELP, "monodepth": _MD1_HELP}
    entries = []
    for lineno, line in enumerate(lines, start=1):
        entry = _parse_line(line.split(), fmt, lineno)
        if entry is None:
            raise DataError(path, f"expected {fmt} format {helps[fmt]}, got {line.strip()!r}", line=lineno)
        entries.append(entry)
    return entries


def shipped_split(name: str) -> Path:
    """Path of a split list shipped with the package, e.g. ``shipped_split("eigen/test_files.txt")``."""
    path = SHIPPED_SPLITS_DIR / name
    if not path.is_file():
        raise DataError(path, "no such shipped split list")
    return path


# --------------------------------------------------------------------------------------------------
# Files: images, LiDAR scans, 16-bit GT maps
# --------------------------------------------------------------------------------------------------


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        raise DataError(path, f"{what} not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(path, f"cannot read {what}: {err}") from None


def resolve_image(stem: str | Path, image_ext: ImageExt = "auto") -> Path:
    """The image file for ``stem`` (a path without extension).

    ``"png"``/``"jpg"`` require that extension; ``"auto"`` takes whichever exists (PNG first).

    Raises:
        DataError: no candidate exists (the message names every candidate tried).
    """
    stem = Path(stem)
    if image_ext not in (*IMAGE_EXTS, "auto"):
        raise ValueError(f"image_ext must be 'png', 'jpg' or 'auto', got {image_ext!r}")
    candidates = [
        stem.with_name(f"{stem.name}.{ext}") for ext in (IMAGE_EXTS if image_ext == "auto" else (image_ext,))
    ]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise DataError(
        candidates[0], "image not found" + (f" (nor {candidates[1]})" if len(candidates) > 1 else "")
    )


def _open_image(path: Path) -> Image.Image:
    """Open and fully decode an image; PIL errors become DataError naming the file."""
    try:
        with Image.open(path) as img:
            # load() forces the full decode, so a truncated or corrupt file fails here and not later.
            img.load()
            return img.copy()
    except FileNotFoundError:
        raise DataError(path, "image not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise DataError(path, f"corrupt or truncated image ({err})") from None


def read_image_size(path: Path) -> tuple[int, int]:
    """``(H, W)`` from the image header (no decode)."""
    try:
        with Image.open(path) as img:
            return img.height, img.width
    except FileNotFoundError:
        raise DataError(path, "image not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise DataError(path, f"corrupt or truncated image ({err})") from None


def read_image(path: str | Path) -> Image.Image:
    """A decoded 8-bit RGB PIL image (grayscale is replicated, an alpha channel is dropped)."""
    path = Path(path)
    img = _open_image(path)
    if img.mode not in ("RGB", "RGBA", "L"):
        raise DataError(path, f"expected an 8-bit RGB or grayscale image, got PIL mode {img.mode!r}")
    return img.convert("RGB") if img.mode != "RGB" else img


def image_to_tensor(img: Image.Image, size: tuple[int, int] | None = None) -> Tensor:
    """``3,H,W`` float32 in [0, 1], resized to ``size = (H, W)`` with PIL's BOX (area) filter.

    BOX averages the source pixels under each output pixel, like the AREA resize monodepth trained with
    (when enlarging, BOX degenerates to nearest neighbour: pick a network size no larger than the data).
    """
    if size is not None and (img.height, img.width) != tuple(size):
        img = img.resize((size[1], size[0]), Image.Resampling.BOX)
    array = np.asarray(img, dtype=np.float32) / 255.0
    return torch.from_numpy(array).permute(2, 0, 1).contiguous()


def load_image(path: str | Path, size: tuple[int, int] | None = None) -> Tensor:
    """Load an image as ``3,H,W`` float32 in [0, 1] (native size, or ``size = (H, W)``).

    Raises:
        DataError: missing, corrupt or truncated PNG/JPEG, or an unsupported pixel format.
    """
    return image_to_tensor(read_image(path), size)


def load_velodyne(path: str | Path) -> np.ndarray:
    """A KITTI LiDAR scan: ``(N,4)`` float32 (x forward, y left, z up, reflectance), little-endian.

    Raises:
        DataError: missing file or a size that is not a whole number of 16-byte points (truncated).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DataError(path, "LiDAR scan not found") from None
    except OSError as err:
        raise DataError(path, f"cannot read LiDAR scan: {err}") from None
    if len(raw) % 16:
        raise DataError(
            path, f"size {len(raw)} bytes is not a multiple of 16 (4 float32 per point): truncated scan"
        )
    return np.frombuffer(raw, dtype="<f4").reshape(-1, 4).astype(np.float32)


def read_uint16_png(path: str | Path) -> np.ndarray:
    """A KITTI 16-bit GT PNG (disparity or depth, value·256, 0 = invalid) as float32 ``(H, W)`` / 256.

    Raises:
        DataError: missing/corrupt file or an image that is not single-channel 16-bit.
    """
    path = Path(path)
    img = _open_image(path)
    if img.mode not in ("I;16", "I;16B", "I;16L"):
        raise DataError(path, f"expected a 16-bit single-channel PNG, got PIL mode {img.mode!r}")
    return np.asarray(img, dtype=np.float32) / 256.0


# --------------------------------------------------------------------------------------------------
# Datasets
# --------------------------------------------------------------------------------------------------


def source_offsets(num_frames: int) -> tuple[int, ...]:
    """Frame offsets of the temporal sources: ``()``, ``(1,)``, ``(-1, 1)``, ``(-2, -1, 1, 2)``, …"""
    if num_frames == 1:
        return ()
    if num_frames == 2:
        return (1,)
    if num_frames > 2 and num_frames % 2 == 1:
        k = num_frames // 2
        return (*range(-k, 0), *range(1, k + 1))
    raise ValueError(f"num_frames must be 1, 2 or odd, got {num_frames}")


def target_position(num_frames: int) -> int:
    """Position of the target in its window of ``num_frames`` frames in time order (2: 0, 3: 1, 5: 2),
    i.e. the number of sources before it in :func:`source_offsets`."""
    return -min(0, *source_offsets(num_frames))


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


class KittiStereoDataset(Dataset, ABC):
    """Shared logic of the KITTI datasets: one split line -> a stereo pair (+ temporal snippet).

    A sample is a dict of tensors (see ``docs/design.md``), at network resolution ``(H, W)``:

    ``left``, ``right`` (``3,H,W``); ``sources``, ``sources_right`` (``S,3,H,W``, only when
    ``num_frames > 1``); ``K`` (``3,3`` float32, intrinsics of ``left`` at ``(H, W)``); ``baseline``
    (``()`` float32, m); ``index`` (``()`` int64, position in the split file); ``native_size``
    (``(2,)`` int64, ``(H_n, W_n)`` of the source images); ``native_focal`` (``()`` float32, fx at native
    resolution). Subclasses add ground truth when ``with_gt`` is set.
    """

    #: The :attr:`SplitEntry.kind` this layout reads.
    kind: str = ""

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
    def load_calib(self, entry: SplitEntry) -> RawCalib:
        """Read the calibration of ``entry`` from disk."""

    def ground_truth(
        self, entry: SplitEntry, calib: RawCalib, native_size: tuple[int, int]
    ) -> dict[str, Tensor]:
        """GT tensors for this entry (already mirrored for camera-3 lines); empty by default."""
        return {}

    # ---- shared logic ------------------------------------------------------------------------------

    def calib(self, entry: SplitEntry) -> RawCalib:
        """The (cached) calibration of ``entry``."""
        key = self.calib_key(entry)
        if key not in self._calibs:
            self._calibs[key] = self.load_calib(entry)
        return self._calibs[key]

    def _resolve(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        """Image path; a missing temporal neighbour is reported against the split line."""
        if offset == 0:
            try:
                return resolve_image(self.image_stem(entry, cam, 0), self.image_ext)
            except DataError as err:
                raise DataError(err.path, f"{err.reason}; listed in {self.split_file}:{entry.line}") from None
        try:
            if entry.frame + offset < 0:
                raise DataError(self.image_stem(entry, cam, 0), f"frame {entry.frame + offset} cannot exist")
            return resolve_image(self.image_stem(entry, cam, offset), self.image_ext)
        except DataError as err:
            raise DataError(
                self.split_file,
                f"temporal neighbour t{offset:+d} of this line is missing ({err}); num_frames="
                f"{self.num_frames} needs frames {list(self.offsets)} around every listed frame of the same"
                " drive: remove the line from the split or lower num_frames",
                line=entry.line,
            ) from None

    def check_files(self) -> None:
        """Resolve every image of every sample now (raises the first DataError) instead of mid-epoch."""
        for entry in self.entries:
            self.calib(entry)
            for offset in (0, *self.offsets):
                for cam in (2, 3):
                    self._resolve(entry, cam, offset)

    def camera(self, index: int) -> tuple[np.ndarray, tuple[int, int], float]:
        """``(K at network resolution (3,3), native (H, W), baseline)`` of sample ``index``."""
        entry = self.entries[index]
        calib = self.calib(entry)
        native = self._native_size(self._resolve(entry, entry.cam, 0), calib)
        return self._intrinsics(entry, calib, native), native, calib.baseline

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
        return scale_intrinsics(K, native, self.size)

    def _load_view(self, path: Path, native: tuple[int, int], mirror: bool) -> Tensor:
        cached = self._image_cache.get(path)
        if cached is None:
            img = read_image(path)
            image_size = (img.height, img.width)
            tensor = image_to_tensor(img, self.size)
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
        left_path = self._resolve(entry, target, 0)
        native = self._native_size(left_path, calib)
        sample: dict[str, Tensor] = {
            "left": self._load_view(left_path, native, mirror),
            "right": self._load_view(self._resolve(entry, partner, 0), native, mirror),
        }
        if self.offsets:
            sample["sources"] = torch.stack(
                [self._load_view(self._resolve(entry, target, o), native, mirror) for o in self.offsets]
            )
            sample["sources_right"] = torch.stack(
                [self._load_view(self._resolve(entry, partner, o), native, mirror) for o in self.offsets]
            )
        sample["K"] = torch.from_numpy(self._intrinsics(entry, calib, native)).float()
        sample["baseline"] = torch.tensor(calib.baseline, dtype=torch.float32)
        sample["index"] = torch.tensor(index, dtype=torch.int64)
        sample["native_size"] = torch.tensor(native, dtype=torch.int64)
        sample["native_focal"] = torch.tensor(calib.projection(target)[0, 0], dtype=torch.float32)
        if self.with_gt:
            sample.update(self.ground_truth(entry, calib, native))
        return sample


def _gt_tensor(array: np.ndarray, path: Path, native: tuple[int, int], mirror: bool) -> Tensor:
    if array.shape != native:
        raise DataError(
            path, f"GT map is {array.shape[0]}x{array.shape[1]}, expected {native[0]}x{native[1]}"
        )
    tensor = torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))
    return tensor.flip(-1) if mirror else tensor


GtSource = Literal["velodyne", "dense", "none"]


class KittiRawDataset(KittiStereoDataset):
    """KITTI raw drives (Eigen-style splits): ``root/<date>/<date>_drive_XXXX_sync/image_0{2,3}/data``.

    Ground truth (``with_gt``), from ``gt_source``:

    * ``"velodyne"``: the protocol's LiDAR depth (``undemon.eval.depth.generate_depth_map``, LiDAR-x depth,
      round-1 pixels) from ``velodyne_points/data/%010d.bin`` and the date's calibration;
    * ``"dense"``: the depth-benchmark map ``<drive>/proj_depth/groundtruth/image_0{2,3}/%010d.png``;
    * ``"none"``: no GT keys.

    GT keys: ``gt_depth`` (``H_n,W_n`` float32 metres, 0 = none) and ``gt_focal`` (``()``, px at native res).
    """

    kind = "raw"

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
        gt_source: GtSource = "velodyne",
        cache_mb: float = 0.0,
    ) -> None:
        if gt_source not in ("velodyne", "dense", "none"):
            raise ValueError(f"gt_source must be 'velodyne', 'dense' or 'none', got {gt_source!r}")
        self.gt_source = gt_source
        super().__init__(
            root, split_file, height, width, num_frames, image_ext, with_gt, split_format, cache_mb
        )

    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        return self.root / entry.folder / f"image_0{cam}" / "data" / f"{entry.frame + offset:010d}"

    def calib_key(self, entry: SplitEntry) -> str:
        return entry.folder.split("/")[0]

    def load_calib(self, entry: SplitEntry) -> RawCalib:
        return load_raw_calib(self.root / self.calib_key(entry))

    def ground_truth(
        self, entry: SplitEntry, calib: RawCalib, native_size: tuple[int, int]
    ) -> dict[str, Tensor]:
        if self.gt_source == "none":
            return {}
        mirror = entry.cam == 3
        if self.gt_source == "dense":
            path = (
                self.root
                / entry.folder
                / "proj_depth"
                / "groundtruth"
                / f"image_0{entry.cam}"
                / f"{entry.frame:010d}.png"
            )
            depth = read_uint16_png(path)
        else:
            path = self.root / entry.folder / "velodyne_points" / "data" / f"{entry.frame:010d}.bin"
            depth = self._velodyne_depth(entry, calib, path, native_size)
        return {
            "gt_depth": _gt_tensor(depth, path, native_size, mirror),
            "gt_focal": torch.tensor(calib.projection(entry.cam)[0, 0], dtype=torch.float32),
        }

    def _velodyne_depth(
        self, entry: SplitEntry, calib: RawCalib, path: Path, native_size: tuple[int, int]
    ) -> np.ndarray:
        # Imported here: the evaluation package imports this module.
        from undemon.eval.depth import generate_depth_map

        return generate_depth_map(
            calib.path.parent, path, cam=entry.cam, vel_depth=True, image_shape=native_size
        )


class KittiStereo2015Dataset(KittiStereoDataset):
    """KITTI 2015 stereo: ``root/training/image_{2,3}/NNNNNN_10.png`` with per-image calibration
    ``training/calib_cam_to_cam/NNNNNN.txt``.

    Temporal neighbours (``num_frames > 1``) are the multi-view frames ``NNNNNN_09``/``NNNNNN_11``.
    GT keys (``with_gt``): ``gt_disp`` (``H_n,W_n`` float32, px, from ``disp_noc_0``, 0 = invalid),
    ``gt_depth`` (``fx·baseline / gt_disp`` with the image's calibration, 0 where invalid), ``gt_focal``.
    """

    kind = "stereo2015"

    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        return self.root / entry.folder / f"image_{cam}" / f"{entry.frame:06d}_{10 + offset:02d}"

    def calib_key(self, entry: SplitEntry) -> str:
        return f"{entry.folder}/{entry.frame}"

    def load_calib(self, entry: SplitEntry) -> RawCalib:
        return load_cam_to_cam_calib(self.root / entry.folder / "calib_cam_to_cam" / f"{entry.frame:06d}.txt")

    def ground_truth(
        self, entry: SplitEntry, calib: RawCalib, native_size: tuple[int, int]
    ) -> dict[str, Tensor]:
        if entry.cam != 2:
            raise DataError(self.split_file, "KITTI 2015 GT exists for the left image only", line=entry.line)
        path = self.root / entry.folder / "disp_noc_0" / f"{entry.frame:06d}_10.png"
        disp = _gt_tensor(read_uint16_png(path), path, native_size, mirror=False)
        focal = calib.focal
        depth = torch.where(disp > 0, focal * calib.baseline / disp.clamp_min(1e-6), torch.zeros_like(disp))
        return {"gt_disp": disp, "gt_depth": depth, "gt_focal": torch.tensor(focal, dtype=torch.float32)}


class KittiOdometryDataset(KittiStereoDataset):
    """KITTI odometry: ``root/sequences/XX/image_{2,3}/%06d.png``, ``calib.txt``, ``root/poses/XX.txt``.

    GT key (``with_gt`` and ``num_frames > 1``): ``gt_poses`` (``S,4,4`` float32) = ``T_{target→source_i}``
    in the coordinates of the camera of ``left`` (the poses file is for cam 0; the fixed cam-0 -> cam-2/3
    offset from ``calib.txt`` is applied, and mirrored samples get ``M·T·M`` with ``M = diag(-1,1,1,1)``).
    """

    kind = "odometry"

    @functools.cached_property
    def _poses(self) -> dict[str, np.ndarray]:
        """Per-instance cache of :meth:`poses` (created on first use, so no ``__init__`` of its own)."""
        return {}

    def image_stem(self, entry: SplitEntry, cam: int, offset: int) -> Path:
        return self.root / "sequences" / entry.folder / f"image_{cam}" / f"{entry.frame + offset:06d}"

    def calib_key(self, entry: SplitEntry) -> str:
        return entry.folder

    def load_calib(self, entry: SplitEntry) -> RawCalib:
        return load_odometry_calib(self.root / "sequences" / entry.folder)

    def poses(self, sequence: str) -> np.ndarray:
        """``(N,4,4)`` cam-0 poses of a sequence (cached)."""
        if sequence not in self._poses:
            self._poses[sequence] = read_poses(self.root / "poses" / f"{sequence}.txt")
        return self._poses[sequence]

    def ground_truth(
        self, entry: SplitEntry, calib: RawCalib, native_size: tuple[int, int]
    ) -> dict[str, Tensor]:
        if not self.offsets:
            return {}
        poses = self.poses(entry.folder)
        pose_file = self.root / "poses" / f"{entry.folder}.txt"
        to_cam = calib.cam0_to_cam(entry.cam)
        mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
        relative = []
        for offset in self.offsets:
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

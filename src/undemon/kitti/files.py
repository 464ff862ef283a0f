"""KITTI data files, each reader next to its writer: RGB images, 16-bit ground-truth PNGs, Velodyne scans,
odometry poses and timestamps, and plain text.

Readers validate what they read and raise :class:`~undemon.errors.DataError` naming the file and what was
expected; nothing is skipped silently. Writers are atomic (:mod:`undemon.io`): a reader never sees a
partial file. ``durable=False`` skips the ``fsync`` calls, for files inside a staging folder that is
renamed into place once complete (the synthetic world), where a crash discards the whole folder anyway.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from PIL import Image, UnidentifiedImageError

from undemon.errors import DataError
from undemon.io import atomic_open, atomic_write_bytes, atomic_write_text

if TYPE_CHECKING:  # torch is imported where a tensor is made: the split and tree tools start without it
    from torch import Tensor

ImageExt = Literal["png", "jpg", "auto"]
IMAGE_EXTS: tuple[str, ...] = ("png", "jpg")
#: KITTI's 16-bit ground-truth PNGs (depth and disparity) store value·256.
UINT16_SCALE = 256.0
UINT16_MAX = 65535


# --------------------------------------------------------------------------------------------------
# Text
# --------------------------------------------------------------------------------------------------


def read_text(path: str | Path, what: str) -> str:
    """The text of ``path``; a missing or unreadable file is a DataError naming it as ``what``."""
    path = Path(path)
    try:
        return path.read_text()
    except FileNotFoundError:
        raise DataError(path, f"{what} not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(path, f"cannot read {what}: {err}") from None


def write_text(path: str | Path, text: str, durable: bool = True) -> None:
    """Write a UTF-8 text file atomically."""
    atomic_write_text(path, text, durable=durable)


def format_numbers(values: Iterable[float], spec: str = "e") -> str:
    """Space-separated numbers in the KITTI text style (``%e`` by default)."""
    return " ".join(format(float(v), spec) for v in values)


def write_matrix_lines(
    path: str | Path, rows: Iterable[Iterable[float]], spec: str = "e", durable: bool = True
) -> None:
    """One line of space-separated numbers per row (KITTI poses, timestamps)."""
    write_text(path, "".join(format_numbers(row, spec) + "\n" for row in rows), durable=durable)


# --------------------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------------------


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


def open_image(path: Path) -> Image.Image:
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
    img = open_image(path)
    if img.mode not in ("RGB", "RGBA", "L"):
        raise DataError(path, f"expected an 8-bit RGB or grayscale image, got PIL mode {img.mode!r}")
    return img.convert("RGB") if img.mode != "RGB" else img


def _fast_decoders() -> dict[str, object]:
    """The optional decoders (``pip install undemon[fastdecode]``) that are installed, by extension."""
    found: dict[str, object] = {}
    try:
        import simplejpeg

        found["jpg"] = simplejpeg
    except ImportError:
        pass
    try:
        import pyspng

        found["png"] = pyspng
    except ImportError:
        pass
    return found


_FAST = _fast_decoders()


def decode_rgb(path: str | Path, fast: bool = True) -> np.ndarray:
    """``H,W,3`` uint8 RGB pixels of a PNG or JPEG (grayscale replicated, alpha dropped).

    With ``fast`` and the ``fastdecode`` extra installed, JPEGs are decoded by libjpeg-turbo through
    ``simplejpeg`` and PNGs by libspng through ``pyspng``: the same pixels as PIL (tested), in a fraction of
    the time. Anything they do not handle (another bit depth, a corrupt file) goes through PIL, which
    raises the DataError naming the file.
    """
    path = Path(path)
    ext = path.suffix.lower().lstrip(".").replace("jpeg", "jpg")
    decoder = _FAST.get(ext) if fast else None
    if decoder is not None:
        try:
            data = path.read_bytes()
            if ext == "jpg":
                array = decoder.decode_jpeg(data, colorspace="RGB")  # type: ignore[attr-defined]
            else:
                array = decoder.load(data)  # type: ignore[attr-defined]
        except FileNotFoundError:
            raise DataError(path, "image not found") from None
        except Exception:  # whatever the library raises, PIL then names the problem
            array = None
        if array is not None and array.dtype == np.uint8:
            if array.ndim == 2:
                return np.repeat(array[..., None], 3, axis=2)
            if array.ndim == 3 and array.shape[2] in (3, 4):
                return np.ascontiguousarray(array[..., :3])
    return np.asarray(read_image(path))


def rgb_to_tensor(array: np.ndarray, size: tuple[int, int] | None = None) -> Tensor:
    """``H,W,3`` uint8 -> ``3,h,w`` float32 in [0, 1] at ``size = (h, w)`` (PIL's BOX filter, see
    :func:`image_to_tensor`); the values are ``uint8 / 255`` in float32, as :func:`image_to_tensor`'s."""
    import torch

    if size is not None and array.shape[:2] != tuple(size):
        array = np.asarray(Image.fromarray(array).resize((size[1], size[0]), Image.Resampling.BOX))
    # The channel-first copy is made on the uint8 array (a quarter of the bytes, and writable, which
    # torch.from_numpy wants), then one conversion and one division: the float32 rounding of numpy's
    # float32 / 255.0.
    chw = np.ascontiguousarray(array.transpose(2, 0, 1))
    return torch.from_numpy(chw).float().div_(255.0)


def image_to_tensor(img: Image.Image, size: tuple[int, int] | None = None) -> Tensor:
    """``3,H,W`` float32 in [0, 1], resized to ``size = (H, W)`` with PIL's BOX (area) filter.

    BOX averages the source pixels under each output pixel, like the AREA resize monodepth trained with
    (when enlarging, BOX degenerates to nearest neighbour: pick a network size no larger than the data).
    """
    if size is not None and (img.height, img.width) != tuple(size):
        img = img.resize((size[1], size[0]), Image.Resampling.BOX)
    import torch

    array = np.asarray(img, dtype=np.float32) / 255.0
    return torch.from_numpy(array).permute(2, 0, 1).contiguous()


def load_image(path: str | Path, size: tuple[int, int] | None = None) -> Tensor:
    """Load an image as ``3,H,W`` float32 in [0, 1] (native size, or ``size = (H, W)``).

    Raises:
        DataError: missing, corrupt or truncated PNG/JPEG, or an unsupported pixel format.
    """
    return image_to_tensor(read_image(path), size)


def write_rgb_png(path: str | Path, image: np.ndarray, durable: bool = True) -> None:
    """8-bit RGB PNG from an ``(H,W,3)`` uint8 array."""
    with atomic_open(path, durable=durable) as handle:
        Image.fromarray(image, "RGB").save(handle, format="PNG", compress_level=1)


def write_rgb_jpeg(path: str | Path, image: np.ndarray, quality: int = 95, durable: bool = True) -> None:
    """8-bit RGB JPEG from an ``(H,W,3)`` uint8 array (KITTI users often convert the PNGs to JPEG)."""
    with atomic_open(path, durable=durable) as handle:
        Image.fromarray(image, "RGB").save(handle, format="JPEG", quality=quality)


# --------------------------------------------------------------------------------------------------
# Velodyne scans
# --------------------------------------------------------------------------------------------------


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


def write_velodyne(path: str | Path, points: np.ndarray, durable: bool = True) -> None:
    """A KITTI Velodyne scan: ``(N,4)`` points x, y, z, reflectance as little-endian float32."""
    atomic_write_bytes(path, np.ascontiguousarray(points, dtype="<f4").tobytes(), durable=durable)


# --------------------------------------------------------------------------------------------------
# 16-bit ground-truth maps (depth, disparity)
# --------------------------------------------------------------------------------------------------


def read_uint16_png(path: str | Path) -> np.ndarray:
    """A KITTI 16-bit GT PNG (disparity or depth, value·256, 0 = invalid) as float32 ``(H, W)`` / 256.

    Raises:
        DataError: missing/corrupt file or an image that is not single-channel 16-bit.
    """
    path = Path(path)
    img = open_image(path)
    if img.mode not in ("I;16", "I;16B", "I;16L"):
        raise DataError(path, f"expected a 16-bit single-channel PNG, got PIL mode {img.mode!r}")
    return np.asarray(img, dtype=np.float32) / UINT16_SCALE


def encode_uint16(values: np.ndarray) -> np.ndarray:
    """KITTI's uint16 encoding of disparity or depth ``(H,W)``: ``round(value·256)`` clipped to 1..65535 so
    that no valid pixel reads as 0; 0, negative and non-finite values (invalid) become 0."""
    valid = np.isfinite(values) & (values > 0)
    scaled = np.where(valid, np.round(np.where(valid, values, 0.0) * UINT16_SCALE), 0.0)
    return np.where(valid, np.clip(scaled, 1, UINT16_MAX), 0).astype(np.uint16)


def write_uint16_png(path: str | Path, values: np.ndarray, durable: bool = True) -> None:
    """16-bit grayscale PNG of ``encode_uint16(values)`` (disparity or depth ``(H,W)``, 0 = invalid)."""
    with atomic_open(path, durable=durable) as handle:
        Image.fromarray(encode_uint16(values)).save(handle, format="PNG", compress_level=1)


# --------------------------------------------------------------------------------------------------
# Odometry poses and timestamps
# --------------------------------------------------------------------------------------------------


def read_poses(path: str | Path) -> np.ndarray:
    """Odometry GT poses (``poses/XX.txt``): ``(N,4,4)`` float64, pose of frame i in frame 0's camera.

    Raises:
        DataError: missing file, or a line without exactly 12 numbers (with its line number).
    """
    path = Path(path)
    text = read_text(path, "pose file")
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


def write_poses(path: str | Path, poses: np.ndarray, durable: bool = True) -> None:
    """Odometry poses ``(N,4,4)`` as ``poses/XX.txt``: the top 3x4 of each, row-major, one line per frame."""
    poses = np.asarray(poses)
    write_matrix_lines(path, poses[:, :3].reshape(len(poses), 12), durable=durable)


def read_times(path: str | Path, count: int | None = None) -> np.ndarray:
    """``times.txt`` of an odometry sequence: one timestamp (s) per frame, float64 ``(N,)``.

    Raises:
        DataError: a missing file, a line that is not one number, or fewer than ``count`` stamps.
    """
    path = Path(path)
    text = read_text(path, "timestamp file")
    stamps = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            stamps.append(float(line))
        except ValueError:
            raise DataError(
                path, f"expected one number (seconds), got {line.strip()!r}", line=lineno
            ) from None
    if count is not None and len(stamps) < count:
        raise DataError(path, f"{len(stamps)} timestamps for {count} poses")
    return np.asarray(stamps, dtype=np.float64)


def write_times(path: str | Path, stamps: Sequence[float], durable: bool = True) -> None:
    """``times.txt``: one timestamp (s) per line."""
    write_matrix_lines(path, np.asarray(stamps, dtype=np.float64)[:, None], durable=durable)

"""KITTI calibration files: the ``key: values`` text format, rectified stereo calibration, writers.

Readers validate their input and raise :class:`~undemon.errors.DataError` naming the file (and the 1-based
line) and what was expected. The writer is the reader's inverse: ``read_calib_file(write_calib_file(...))``
gives back the numbers as written.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from undemon.errors import DataError
from undemon.kitti.files import read_text, write_text
from undemon.kitti.layout import CAM_TO_CAM, ODOMETRY_CALIB, VELO_TO_CAM

# The KITTI devkit rule (also used by monodepth): a value made only of these characters is numeric.
_NUMERIC_CHARS = frozenset("0123456789.e+- \t")


def read_calib_file(path: str | Path) -> dict[str, np.ndarray | str]:
    """Parse a KITTI ``key: values`` calibration file.

    A value made only of ``0-9 . e + -`` and blanks becomes a float64 vector (shape ``(n,)``), any other
    value (e.g. ``calib_time: 09-Jan-2012 13:57:47``) stays a string. Blank lines are allowed.

    Raises:
        DataError: missing/unreadable file, a line without ``:``, an empty or repeated key, or numbers that
            do not parse (``1.2.3``); line-level errors carry the 1-based line number.
    """
    path = Path(path)
    text = read_text(path, "calibration file")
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
    velo = date_dir / VELO_TO_CAM
    return load_cam_to_cam_calib(date_dir / CAM_TO_CAM, velo if velo.is_file() else None)


def load_odometry_calib(seq_dir: str | Path) -> RawCalib:
    """Calibration of one odometry sequence (``sequences/XX/calib.txt`` with ``P0..P3`` and ``Tr``).

    ``P2``/``P3`` become ``P_rect_02``/``P_rect_03``; ``Tr`` (LiDAR -> rectified cam 0) is optional.
    """
    path = Path(seq_dir) / ODOMETRY_CALIB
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


def write_calib_file(path: str | Path, entries: Sequence[tuple[str, str]], durable: bool = True) -> None:
    """A KITTI calibration text file, one ``key: value`` line per entry, written atomically."""
    write_text(path, "".join(f"{key}: {value}\n" for key, value in entries), durable=durable)

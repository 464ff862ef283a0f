"""KITTI split lists: parsing (monodepth2, odometry and monodepth formats), the shipped lists, writing.

Every line becomes a :class:`SplitEntry`; a line that fits no format is a DataError naming the file, the
1-based line and the expected format. Split paths in configs are absolute, relative to a dataset root,
or ``pkg://<name>`` for a list shipped with the package (``pkg://eigen/test_files.txt``), see
:func:`resolve_split_path`.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from undemon.errors import DataError
from undemon.kitti.files import read_text, write_text

#: Split lists shipped with the package (copies of the monodepth / monodepth2 lists, see its README).
SHIPPED_SPLITS_DIR = Path(__file__).resolve().parent / "split_lists"
PKG_PREFIX = "pkg://"
#: Old names of shipped folders, still accepted (with a warning) in ``pkg://`` paths.
_DEPRECATED_SHIPPED = {"odom/": "odometry/", "kitti_stereo_2015/": "kitti_stereo/"}
SPLIT_FORMATS: tuple[str, ...] = ("monodepth2", "odometry", "monodepth")
SplitKind = Literal["raw", "odometry", "kitti_stereo"]
_SIDES = {"l": 2, "2": 2, "r": 3, "3": 3}


@dataclass(frozen=True)
class SplitEntry:
    """One line of a split list.

    Attributes:
        kind: ``"raw"`` (KITTI raw drive), ``"odometry"`` or ``"kitti_stereo"`` (KITTI 2015 ``training``).
        folder: raw ``"<date>/<date>_drive_XXXX_sync"``; odometry the two-digit sequence ``"09"``;
            KITTI 2015 the folder holding ``image_2`` (``"training"``).
        frame: raw/odometry frame number; KITTI 2015 image index (``000042_10`` -> 42).
        cam: 2 (``l``) or 3 (``r``), the camera the line names (the sample's ``left``).
        line: 1-based line number in the split file.
    """

    kind: SplitKind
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
_STEREO_PATH = re.compile(r"^(?P<folder>.+)/image_(?P<cam>[23])/(?P<frame>\d{6})_10\.(?P<ext>png|jpg)$")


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
    for kind, pattern in (("raw", _RAW_PATH), ("kitti_stereo", _STEREO_PATH)):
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
    lines = read_text(path, "split file").splitlines()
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
    for old, new in _DEPRECATED_SHIPPED.items():
        if name.startswith(old):
            warnings.warn(
                f"{PKG_PREFIX}{name}: the shipped folder {old} is now {new}", DeprecationWarning, stacklevel=2
            )
            name = new + name[len(old) :]
    path = SHIPPED_SPLITS_DIR / name
    if not path.is_file():
        raise DataError(path, "no such shipped split list")
    return path


def shipped_splits() -> list[str]:
    """Names of every shipped list (``eigen/test_files.txt``, ...), sorted."""
    return sorted(str(p.relative_to(SHIPPED_SPLITS_DIR)) for p in SHIPPED_SPLITS_DIR.rglob("*.txt"))


def resolve_split_path(value: str | Path, dataset_root: str | Path) -> Path:
    """A split path from a config: ``pkg://<name>`` (a shipped list), absolute, or relative to
    ``dataset_root``."""
    text = str(value)
    if text.startswith(PKG_PREFIX):
        return shipped_split(text[len(PKG_PREFIX) :])
    path = Path(text)
    return path if path.is_absolute() else Path(dataset_root) / path


def format_split_line(entry: SplitEntry, fmt: str = "monodepth2") -> str:
    """The text of one split line (no newline) in ``fmt``; :func:`parse_split_file` reads it back.

    ``monodepth2`` (raw drives): ``<folder> <frame> <l|r>``; ``odometry``: ``<seq> <frame> <l|r>``;
    ``monodepth`` (KITTI 2015 or raw, left/right image paths with ``.png``).
    """
    side = "l" if entry.cam == 2 else "r"
    if fmt == "monodepth2":
        return f"{entry.folder} {entry.frame} {side}"
    if fmt == "odometry":
        return f"{int(entry.folder)} {entry.frame} {side}"
    if fmt == "monodepth":
        if entry.kind == "kitti_stereo":
            left, right = (f"{entry.folder}/image_{c}/{entry.frame:06d}_10.png" for c in (2, 3))
        else:
            left, right = (f"{entry.folder}/image_0{c}/data/{entry.frame:010d}.png" for c in (2, 3))
        return f"{left} {right}"
    raise ValueError(f"format must be one of {SPLIT_FORMATS}, got {fmt!r}")


def write_split_file(path: str | Path, lines: Iterable[str], durable: bool = True) -> None:
    """A split list, one line each (e.g. from :func:`format_split_line`), written atomically."""
    write_text(path, "".join(f"{line}\n" for line in lines), durable=durable)

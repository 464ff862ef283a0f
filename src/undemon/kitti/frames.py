"""Frame addressing inside a KITTI drive or sequence: which frames a temporal snippet reads, and which of
them exist (the boundary policy), plus the one directory listing that tells a drive's frame range.

A split line names one frame ``t`` of a drive (raw), a sequence (odometry) or a multi-view sequence
(KITTI 2015). A snippet of ``num_frames`` frames reads the sources at ``t + offset`` for each offset of
:func:`source_offsets`. KITTI drives have ends: the first frame has no ``t-1``, the last no ``t+1``. The
policy (:func:`snippet_sources`, pure, no I/O): a source outside the drive's frame range is *filled*
with the target frame itself and flagged invalid, so it contributes no temporal loss term and no line is
lost; a source inside the range must exist on disk (a missing one is an error naming the file, raised
by the dataset, not here).

A drive's frame range comes from one listing of its image folder (:func:`list_frames`), not from the
split lists: a tree that holds frames 0-107 of a drive has range 0..107 whatever a list references.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

#: Image names of the raw (``%010d``) and odometry (``%06d``) trees, PNG or JPEG.
_FRAME_NAME = re.compile(r"^(\d+)\.(?:png|jpg)$")
#: KITTI 2015 multi-view images ``NNNNNN_FF.png``: index and frame of the multi-view sequence.
_STEREO_NAME = re.compile(r"^(\d{6})_(\d{2})\.(?:png|jpg)$")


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
    i.e. the number of sources before it in :func:`source_offsets`, and the index of the ``t+1`` source
    among the sources."""
    return -min(0, *source_offsets(num_frames))


@dataclass(frozen=True)
class FrameRange:
    """The frames ``first..last`` (inclusive) that a drive / sequence has."""

    first: int
    last: int

    def __post_init__(self) -> None:
        if self.last < self.first:
            raise ValueError(f"empty frame range {self.first}..{self.last}")

    def __contains__(self, frame: object) -> bool:
        return isinstance(frame, int) and self.first <= frame <= self.last

    def __len__(self) -> int:
        return self.last - self.first + 1

    @classmethod
    def of(cls, frames: Iterable[int]) -> FrameRange:
        """The smallest range holding every frame of ``frames`` (a non-empty iterable)."""
        values = list(frames)
        if not values:
            raise ValueError("no frames to take a range from")
        return cls(min(values), max(values))


@dataclass(frozen=True)
class Snippet:
    """The frames one sample reads: ``frames[i]`` for source ``i`` (the target frame where the source
    falls outside the drive), ``valid[i]`` whether that source is a real neighbour."""

    target: int
    frames: tuple[int, ...]
    valid: tuple[bool, ...]

    @property
    def at_boundary(self) -> bool:
        """Whether at least one source was filled (the sample used the boundary policy)."""
        return not all(self.valid)


def snippet_sources(frame: int, offsets: Sequence[int], frame_range: FrameRange) -> Snippet:
    """The boundary policy for a line at ``frame``: each source ``frame + offset`` inside
    ``frame_range`` is read, each one outside is filled with ``frame`` and flagged invalid.

    Raises:
        ValueError: the target ``frame`` itself lies outside ``frame_range`` (the caller names the file).
    """
    if frame not in frame_range:
        raise ValueError(
            f"frame {frame} lies outside the frame range {frame_range.first}..{frame_range.last}"
        )
    frames, valid = [], []
    for offset in offsets:
        source = frame + offset
        inside = source in frame_range
        frames.append(source if inside else frame)
        valid.append(inside)
    return Snippet(frame, tuple(frames), tuple(valid))


def list_frames(image_dir: str | Path) -> set[int] | None:
    """Frame numbers of the images (``<digits>.png|jpg``) in ``image_dir`` from one directory listing;
    ``None`` when the folder does not exist. Other files are ignored."""
    try:
        with os.scandir(image_dir) as entries:
            names = [e.name for e in entries]
    except (FileNotFoundError, NotADirectoryError):
        return None
    frames = set()
    for name in names:
        match = _FRAME_NAME.match(name)
        if match:
            frames.add(int(match[1]))
    return frames


def list_stereo_frames(image_dir: str | Path) -> dict[int, set[int]] | None:
    """For a KITTI 2015 ``image_2`` folder: image index -> frames of its multi-view sequence present
    (``000042_10.png`` -> ``{42: {10}}``); ``None`` when the folder does not exist."""
    try:
        with os.scandir(image_dir) as entries:
            names = [e.name for e in entries]
    except (FileNotFoundError, NotADirectoryError):
        return None
    out: dict[int, set[int]] = {}
    for name in names:
        match = _STEREO_NAME.match(name)
        if match:
            out.setdefault(int(match[1]), set()).add(int(match[2]))
    return out

"""The drive-end (boundary) policy of undemon.kitti.frames, on its own and over every shipped split list."""

from __future__ import annotations

import collections
import functools
from pathlib import Path

import pytest

from undemon.kitti.frames import (
    FrameRange,
    list_frames,
    list_stereo_frames,
    snippet_sources,
    source_offsets,
    target_position,
)
from undemon.kitti.layout import STEREO_KEY_FRAME
from undemon.kitti.splits import parse_split_file, shipped_split, shipped_splits


def test_snippet_sources_fills_and_flags_the_sources_outside_the_range() -> None:
    drive = FrameRange(0, 9)
    assert snippet_sources(5, (-1, 1), drive).frames == (4, 6)
    assert snippet_sources(5, (-1, 1), drive).valid == (True, True)
    first = snippet_sources(0, (-1, 1), drive)
    assert first.frames == (0, 1) and first.valid == (False, True) and first.at_boundary
    last = snippet_sources(9, (-2, -1, 1, 2), drive)
    assert last.frames == (7, 8, 9, 9) and last.valid == (True, True, False, False)
    assert snippet_sources(8, (1,), drive).valid == (True,)
    assert snippet_sources(9, (1,), drive).valid == (False,)
    assert snippet_sources(3, (), drive).frames == () and not snippet_sources(3, (), drive).at_boundary
    # A range that does not start at 0 (a tree holding part of a drive).
    assert snippet_sources(100, (-1, 1), FrameRange(100, 101)).valid == (False, True)
    with pytest.raises(ValueError, match=r"frame 10 lies outside the frame range 0\.\.9"):
        snippet_sources(10, (-1, 1), drive)
    with pytest.raises(ValueError, match="empty frame range"):
        FrameRange(3, 2)


def test_offsets_and_target_position() -> None:
    assert [source_offsets(n) for n in (1, 2, 3, 5)] == [(), (1,), (-1, 1), (-2, -1, 1, 2)]
    # target_position is also the index of the t+1 source.
    for n in (2, 3, 5, 7):
        assert source_offsets(n)[target_position(n)] == 1


def test_list_frames_reads_one_listing(tmp_path: Path) -> None:
    assert list_frames(tmp_path / "missing") is None
    for name in ("0000000003.png", "0000000005.jpg", "0000000004.png", "timestamps.txt", "x.png"):
        (tmp_path / name).touch()
    assert list_frames(tmp_path) == {3, 4, 5}
    stereo = tmp_path / "image_2"
    stereo.mkdir()
    for name in ("000000_10.png", "000000_11.png", "000001_10.jpg", "000001_09.jpg", "000002_10.png.tmp"):
        (stereo / name).touch()
    assert list_stereo_frames(stereo) == {0: {10, 11}, 1: {9, 10}}


@functools.cache
def _entries(name: str) -> list:
    return parse_split_file(shipped_split(name))


@functools.cache
def _drive_ranges() -> dict[tuple[str, str], FrameRange]:
    """Each drive's range as the shipped lists know it: frame 0 to the largest frame any list names."""
    last: dict[tuple[str, str], int] = collections.defaultdict(int)
    for name in shipped_splits():
        for entry in _entries(name):
            key = (entry.kind, entry.folder)
            last[key] = max(last[key], entry.frame)
    return {key: FrameRange(0, frame) for key, frame in last.items()}


@pytest.mark.parametrize("name", shipped_splits())
@pytest.mark.parametrize("num_frames", [1, 2, 3])
def test_every_line_of_every_shipped_list_passes_the_boundary_policy(name: str, num_frames: int) -> None:
    ranges = _drive_ranges()
    offsets = source_offsets(num_frames)
    entries = _entries(name)
    boundary = 0
    for entry in entries:
        if entry.kind == "kitti_stereo":
            # The multi-view sequences have frames 00..20 around the annotated frame 10; with only
            # data_scene_flow installed (frames 10 and 11) every t-1 is a sequence end.
            multiview = FrameRange(entry.frame - STEREO_KEY_FRAME, entry.frame + 10)
            assert snippet_sources(entry.frame, offsets, multiview).valid == (True,) * len(offsets)
            frame_range = FrameRange(entry.frame, entry.frame + 1)
        else:
            frame_range = ranges[(entry.kind, entry.folder)]
        snippet = snippet_sources(entry.frame, offsets, frame_range)
        # Independently of the function: a source is read iff it lies in the drive.
        expected = tuple(frame_range.first <= entry.frame + o <= frame_range.last for o in offsets)
        assert snippet.valid == expected, f"{name}:{entry.line}"
        assert all(f in frame_range for f in snippet.frames), f"{name}:{entry.line}"
        assert snippet.frames == tuple(
            entry.frame + o if ok else entry.frame for o, ok in zip(offsets, expected, strict=True)
        )
        boundary += snippet.at_boundary
    if num_frames == 1:
        assert boundary == 0
    if name == "eigen_full/train_files.txt" and num_frames == 3:
        # The 62 lines at frame 0, plus the 64 at a drive's last referenced frame.
        assert boundary == 62 + 64
    if name == "eigen_full/val_files.txt" and num_frames == 3:
        assert boundary == 4 + 2
    if name.startswith("odometry/") and num_frames == 2:
        assert boundary == 1  # the pair list's last line, the sequence's last listed frame

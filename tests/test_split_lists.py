"""The split lists shipped in ``undemon/kitti/split_lists`` parse and hold what their sources say they hold.

No ``../shared`` needed: every expected figure below is written down by the lists' sources (monodepth2's
and monodepth's repositories, as counted in ``split_lists/README.md`` and the evaluation protocol's
notes), so a truncated, re-sorted or edited copy fails here. (``test_kitti.py`` also compares the copies
byte for byte with ``../shared`` when that folder is there.)
"""

from __future__ import annotations

import hashlib
import re
from collections import Counter

import pytest

from undemon.kitti.splits import (
    PKG_PREFIX,
    SHIPPED_SPLITS_DIR,
    SplitEntry,
    parse_split_file,
    resolve_split_path,
)

EIGEN_TEST = "eigen/test_files.txt"
EIGEN_TRAIN = "eigen_full/train_files.txt"
EIGEN_VAL = "eigen_full/val_files.txt"
# monodepth2's list, as published (the hash its users check against).
EIGEN_TEST_SHA256 = "e226d4ca16e0e6e9695435014347dcf973588531330536fd8a68d298ef091a6b"
# Eigen test frames per capture date; 28 drives.
EIGEN_TEST_PER_DATE = {
    "2011_09_26": 522,
    "2011_09_28": 25,
    "2011_09_29": 25,
    "2011_09_30": 75,
    "2011_10_03": 50,
}
# Odometry sequences 09 and 10 as raw drives, which monodepth2's eigen_full training list contains.
SEQ_09_10_DRIVES = {
    "2011_09_30/2011_09_30_drive_0033_sync": 3080,
    "2011_09_30/2011_09_30_drive_0034_sync": 2346,
}
RAW_LINE = re.compile(r"(?P<date>\d{4}_\d\d_\d\d)/(?P=date)_drive_\d{4}_sync \d+ [lr]")


def _parse(name: str) -> list[SplitEntry]:
    return parse_split_file(SHIPPED_SPLITS_DIR / name)


def _frames(entries: list[SplitEntry]) -> set[tuple[str, int]]:
    return {(e.folder, e.frame) for e in entries}


def test_every_shipped_list_resolves_by_its_package_name(tmp_path) -> None:
    names = sorted(p.relative_to(SHIPPED_SPLITS_DIR).as_posix() for p in SHIPPED_SPLITS_DIR.rglob("*.txt"))
    assert names == [
        EIGEN_TEST,
        EIGEN_TRAIN,
        EIGEN_VAL,
        "kitti_stereo/test_files.txt",
        "odometry/test_files_09.txt",
        "odometry/test_files_10.txt",
    ]
    for name in names:
        assert resolve_split_path(f"{PKG_PREFIX}{name}", tmp_path) == SHIPPED_SPLITS_DIR / name


def test_eigen_test_split() -> None:
    path = SHIPPED_SPLITS_DIR / EIGEN_TEST
    assert hashlib.sha256(path.read_bytes()).hexdigest() == EIGEN_TEST_SHA256
    lines = path.read_text().splitlines()
    # "<date>/<date>_drive_XXXX_sync <10-digit frame> l": every frame from image_02.
    assert all(re.fullmatch(r"\d{4}_\d\d_\d\d/\d{4}_\d\d_\d\d_drive_\d{4}_sync \d{10} l", ln) for ln in lines)
    entries = _parse(EIGEN_TEST)
    assert len(entries) == 697 and [e.line for e in entries] == list(range(1, 698))
    assert {e.kind for e in entries} == {"raw"} and {e.cam for e in entries} == {2}
    assert Counter(e.folder.split("/")[0] for e in entries) == EIGEN_TEST_PER_DATE
    assert len({e.folder for e in entries}) == 28
    assert len(_frames(entries)) == 697  # no frame twice
    assert entries[0] == SplitEntry("raw", "2011_09_26/2011_09_26_drive_0002_sync", 69, 2, 1)


def test_eigen_full_train_and_val() -> None:
    test, train, val = _parse(EIGEN_TEST), _parse(EIGEN_TRAIN), _parse(EIGEN_VAL)
    for name, entries, frames in ((EIGEN_TRAIN, train, 22600), (EIGEN_VAL, val, 888)):
        # Every frame twice, once per camera (a right-camera line becomes a mirrored pair).
        assert len(entries) == 2 * frames and Counter(e.cam for e in entries) == {2: frames, 3: frames}
        assert len(_frames(entries)) == frames
        assert all(RAW_LINE.fullmatch(ln) for ln in (SHIPPED_SPLITS_DIR / name).read_text().splitlines())
    # No Eigen test drive is trained or validated on; validation frames are not training frames.
    test_drives = {e.folder for e in test}
    assert not test_drives & {e.folder for e in train} and not test_drives & {e.folder for e in val}
    assert not _frames(val) & _frames(train)
    folders = Counter(e.folder for e in train)
    assert {drive: folders[drive] for drive in SEQ_09_10_DRIVES} == SEQ_09_10_DRIVES


@pytest.mark.parametrize(("sequence", "pairs"), [("09", 1590), ("10", 1200)])
def test_odometry_test_lists(sequence: str, pairs: int) -> None:
    entries = _parse(f"odometry/test_files_{sequence}.txt")
    # monodepth2: "<seq> <i> l" for the frame pairs (i, i+1): one line less than the sequence's frames.
    assert [e.frame for e in entries] == list(range(pairs))
    assert {(e.kind, e.folder, e.cam) for e in entries} == {("odometry", sequence, 2)}
    first = (SHIPPED_SPLITS_DIR / f"odometry/test_files_{sequence}.txt").read_text().splitlines()[0]
    assert first == f"{int(sequence)} 0 l"


def test_kitti_stereo_test_list() -> None:
    path = SHIPPED_SPLITS_DIR / "kitti_stereo/test_files.txt"
    lines = path.read_text().splitlines()
    assert lines == [f"training/image_2/{i:06d}_10.jpg training/image_3/{i:06d}_10.jpg" for i in range(200)]
    entries = parse_split_file(path)
    assert [e.frame for e in entries] == list(range(200))
    assert {(e.kind, e.folder, e.cam) for e in entries} == {("kitti_stereo", "training", 2)}

"""Is a KITTI tree complete for a split list? Every file the list's lines reference, counted per drive.

What a line references (paths from :mod:`undemon.kitti.layout`):

* always: the left and right images of its frame and of each temporal neighbour ``num_frames`` reads
  (a neighbour outside the drive, at its first or last frame, is a drive end: counted, not required;
  :mod:`undemon.kitti.frames`), and the calibration (raw: ``<date>/calib_cam_to_cam.txt``; odometry:
  ``sequences/XX/calib.txt``; KITTI 2015: ``calib_cam_to_cam/NNNNNN.txt``);
* for an *evaluated* list (validation / test, ground truth read): raw adds the Velodyne scan of the frame
  and ``<date>/calib_velo_to_cam.txt``, KITTI 2015 ``disp_noc_0/NNNNNN_10.png``, odometry
  ``poses/XX.txt``.

Existence comes from one listing per folder, not one ``stat`` per file, so checking a list as long as
the 45,200-line ``eigen_full`` training list stays cheap.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from undemon.kitti.frames import FrameRange, list_frames, list_stereo_frames, snippet_sources, source_offsets
from undemon.kitti.layout import STEREO_KEY_FRAME, OdometryLayout, RawLayout, StereoLayout, drive_date
from undemon.kitti.splits import SplitEntry


@dataclass
class DriveReport:
    """What one drive (sequence, KITTI 2015 folder) of a split references and what of it exists.

    ``referenced``/``present`` count distinct files; ``missing`` lists the missing ones (paths relative
    to the root, sorted); ``boundary`` counts neighbour references that fall outside the drive (its
    first or last frame) and so need no file; ``folder_missing`` is set when the drive's image folder
    does not exist at all.
    """

    folder: str
    lines: int = 0
    referenced: int = 0
    present: int = 0
    boundary: int = 0
    folder_missing: bool = False
    missing: list[str] = field(default_factory=list)


@dataclass
class SplitReport:
    """The check of one split list: per drive, plus the calibration files it needs."""

    split: str
    lines: int
    num_frames: int
    evaluated: bool
    drives: list[DriveReport]
    calibration: dict[str, bool]

    @property
    def missing_count(self) -> int:
        return sum(len(d.missing) for d in self.drives) + sum(not ok for ok in self.calibration.values())

    @property
    def referenced(self) -> int:
        return sum(d.referenced for d in self.drives) + len(self.calibration)


class _Listings:
    """One directory listing per folder, cached: existence checks without a ``stat`` per file."""

    def __init__(self) -> None:
        self._names: dict[Path, set[str] | None] = {}

    def names(self, folder: Path) -> set[str]:
        if folder not in self._names:
            try:
                with os.scandir(folder) as entries:
                    self._names[folder] = {e.name for e in entries}
            except (FileNotFoundError, NotADirectoryError):
                self._names[folder] = None
        return self._names[folder] or set()

    def exists(self, path: Path) -> bool:
        return path.name in self.names(path.parent)


def _relative(path: Path, root: Path) -> str:
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


def check_split(
    root: str | Path,
    entries: Iterable[SplitEntry],
    split: str,
    num_frames: int = 1,
    evaluated: bool = False,
    image_ext: str = "auto",
) -> SplitReport:
    """Check that the tree at ``root`` holds every file the lines ``entries`` of ``split`` reference.

    ``root`` is the tree the lines are relative to (the raw root holding the date folders, the odometry
    root holding ``sequences/``, or the KITTI 2015 root holding ``training/``). ``image_ext``: ``auto``
    accepts a PNG or a JPEG for each image, ``png``/``jpg`` only that one.
    """
    root = Path(root)
    entries = list(entries)
    offsets = source_offsets(num_frames)
    exts = ("png", "jpg") if image_ext == "auto" else (image_ext,)
    listings = _Listings()
    raw, odometry, stereo = RawLayout(root), OdometryLayout(root), StereoLayout(root)
    drives: dict[str, DriveReport] = {}
    # Per drive: image references as (folder path, file name without extension), other files as paths.
    images: dict[str, set[tuple[Path, str]]] = {}
    others: dict[str, set[Path]] = {}
    calibration: dict[Path, bool] = {}
    ranges: dict[object, FrameRange | None] = {}
    image_dirs: dict[tuple[str, int], Path] = {}
    stereo_frames: dict[str, dict[int, set[int]]] = {}

    for entry in entries:
        folder = entry.folder
        report = drives.get(folder)
        if report is None:
            report = drives[folder] = DriveReport(folder)
            for cam in (2, 3):
                layout = raw if entry.kind == "raw" else odometry if entry.kind == "odometry" else stereo
                image_dirs[(folder, cam)] = layout.image_dir(folder, cam)
        report.lines += 1
        extra = others.setdefault(folder, set())
        if entry.kind == "raw":
            date = drive_date(folder)
            calibration[raw.cam_to_cam(date)] = True
            if evaluated:
                calibration[raw.velo_to_cam(date)] = True
                extra.add(raw.velodyne_dir(folder) / f"{raw.frame_name(entry.frame)}.bin")
        elif entry.kind == "odometry":
            calibration[odometry.calib(folder)] = True
            if evaluated:
                calibration[odometry.poses(folder)] = True
        else:
            extra.add(stereo.calib(folder, entry.frame))
            if evaluated:
                extra.add(stereo.disparity(folder, entry.frame))

        # The drive's frame range, from one listing of its camera-2 images.
        if entry.kind == "kitti_stereo":
            if folder not in stereo_frames:
                listed = list_stereo_frames(image_dirs[(folder, 2)])
                report.folder_missing = listed is None
                stereo_frames[folder] = listed or {}
            present = stereo_frames[folder].get(entry.frame)
            key: object = (folder, entry.frame)
            ranges[key] = (
                FrameRange.of(entry.frame + f - STEREO_KEY_FRAME for f in present) if present else None
            )
        else:
            key = folder
            if key not in ranges:
                frames = list_frames(image_dirs[(folder, 2)])
                report.folder_missing = frames is None
                ranges[key] = FrameRange.of(frames) if frames else None
        frame_range = ranges[key]
        wanted = [entry.frame]
        if offsets:
            if frame_range is not None and entry.frame in frame_range:
                snippet = snippet_sources(entry.frame, offsets, frame_range)
                wanted += [f for f, ok in zip(snippet.frames, snippet.valid, strict=True) if ok]
                report.boundary += sum(not ok for ok in snippet.valid)
            else:
                # The target itself is missing: its neighbours are required as far as the line knows.
                wanted += [entry.frame + o for o in offsets if entry.frame + o >= 0]
        refs = images.setdefault(folder, set())
        for frame in wanted:
            if entry.kind == "kitti_stereo":
                name = stereo.frame_name(entry.frame, STEREO_KEY_FRAME + frame - entry.frame)
            elif entry.kind == "raw":
                name = raw.frame_name(frame)
            else:
                name = odometry.frame_name(frame)
            refs.add((image_dirs[(folder, 2)], name))
            refs.add((image_dirs[(folder, 3)], name))

    for folder, report in drives.items():
        missing = []
        for directory, name in images.get(folder, ()):
            listed = listings.names(directory)
            if not any(f"{name}.{ext}" in listed for ext in exts):
                missing.append(directory / f"{name}.{exts[0]}")
        missing += [path for path in others.get(folder, ()) if not listings.exists(path)]
        report.referenced = len(images.get(folder, ())) + len(others.get(folder, ()))
        report.present = report.referenced - len(missing)
        report.missing = sorted(_relative(p, root) for p in missing)
    return SplitReport(
        split=split,
        lines=len(entries),
        num_frames=num_frames,
        evaluated=evaluated,
        drives=list(drives.values()),
        calibration={_relative(p, root): listings.exists(p) for p in sorted(calibration)},
    )


def raw_archives(entries: Iterable[SplitEntry]) -> list[str]:
    """The KITTI raw archives a list of raw lines needs: one ``<date>_calib.zip`` per date and one
    ``<drive>_sync.zip`` per drive (names as on the KITTI raw download page), sorted."""
    names: set[str] = set()
    for entry in entries:
        if entry.kind != "raw":
            continue
        names.add(f"{drive_date(entry.folder)}_calib.zip")
        names.add(f"{entry.folder.split('/')[-1]}.zip")
    return sorted(names)


#: The archives of the other two trees (KITTI 2015 scene flow and odometry benchmark downloads).
OTHER_ARCHIVES: dict[str, tuple[str, ...]] = {
    "kitti_stereo": ("data_scene_flow.zip", "data_scene_flow_calib.zip"),
    "odometry": ("data_odometry_color.zip", "data_odometry_calib.zip", "data_odometry_poses.zip"),
}

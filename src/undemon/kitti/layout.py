"""Where every file of the three KITTI trees lives: raw drives, KITTI 2015 stereo, odometry.

The one place that spells out these paths: the datasets read through it, the LiDAR ground truth and the
tree check find their files with it, and the synthetic world writes through it, so a world written here
is read back by the very same code that reads real KITTI.

Image paths are *stems* (no extension): a tree may hold PNG (as downloaded) or JPEG (after the common
conversion); :func:`undemon.kitti.files.resolve_image` picks the file.

::

    raw (root = the folder holding the date folders)
      <date>/calib_cam_to_cam.txt, calib_velo_to_cam.txt
      <date>/<date>_drive_XXXX_sync/image_02|image_03/data/%010d.png
                                    velodyne_points/data/%010d.bin
                                    proj_depth/groundtruth/image_02|image_03/%010d.png   (dense depth GT)
    KITTI 2015 (root = the folder holding training/)
      training/image_2|image_3/NNNNNN_10.png  (and the multi-view frames NNNNNN_09, NNNNNN_11, ...)
      training/disp_noc_0|disp_occ_0/NNNNNN_10.png, training/calib_cam_to_cam/NNNNNN.txt
    odometry (root = the folder holding sequences/ and poses/)
      sequences/XX/image_2|image_3/%06d.png, sequences/XX/calib.txt, sequences/XX/times.txt
      poses/XX.txt
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

CAM_TO_CAM = "calib_cam_to_cam.txt"
VELO_TO_CAM = "calib_velo_to_cam.txt"
ODOMETRY_CALIB = "calib.txt"
ODOMETRY_TIMES = "times.txt"
#: The KITTI 2015 image the ground truth belongs to is frame 10 of its multi-view sequence.
STEREO_KEY_FRAME = 10


def drive_date(folder: str) -> str:
    """The date of a raw drive folder ``<date>/<date>_drive_XXXX_sync`` (its first component)."""
    return folder.split("/")[0]


@dataclass(frozen=True)
class RawLayout:
    """The KITTI raw tree at ``root``; ``folder`` is a split line's ``<date>/<date>_drive_XXXX_sync``."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    def drive(self, folder: str) -> Path:
        return self.root / folder

    def date_dir(self, date: str) -> Path:
        """The folder with the date's calibration files."""
        return self.root / date

    def cam_to_cam(self, date: str) -> Path:
        return self.root / date / CAM_TO_CAM

    def velo_to_cam(self, date: str) -> Path:
        return self.root / date / VELO_TO_CAM

    def image_dir(self, folder: str, cam: int) -> Path:
        return self.root / folder / f"image_0{cam}" / "data"

    def image_stem(self, folder: str, cam: int, frame: int) -> Path:
        return self.image_dir(folder, cam) / self.frame_name(frame)

    @staticmethod
    def frame_name(frame: int) -> str:
        """The file name of a frame without extension (images and scans): ``%010d``."""
        return f"{frame:010d}"

    def velodyne_dir(self, folder: str) -> Path:
        return self.root / folder / "velodyne_points" / "data"

    def velodyne(self, folder: str, frame: int) -> Path:
        return self.velodyne_dir(folder) / f"{self.frame_name(frame)}.bin"

    def dense_depth(self, folder: str, cam: int, frame: int) -> Path:
        return self.root / folder / "proj_depth" / "groundtruth" / f"image_0{cam}" / f"{frame:010d}.png"


@dataclass(frozen=True)
class StereoLayout:
    """The KITTI 2015 stereo tree at ``root``; ``folder`` is ``training`` (or ``testing``)."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    def image_dir(self, folder: str, cam: int) -> Path:
        return self.root / folder / f"image_{cam}"

    @staticmethod
    def frame_name(index: int, frame: int = STEREO_KEY_FRAME) -> str:
        """``<index:06d>_<frame:02d>``: image ``index``, frame ``frame`` of its multi-view sequence."""
        return f"{index:06d}_{frame:02d}"

    def image_stem(self, folder: str, cam: int, index: int, frame: int = STEREO_KEY_FRAME) -> Path:
        """``<folder>/image_<cam>/<index:06d>_<frame:02d>`` (frame 10 is the annotated one)."""
        return self.image_dir(folder, cam) / self.frame_name(index, frame)

    def disparity(self, folder: str, index: int, occluded: bool = False) -> Path:
        """Ground-truth disparity: ``disp_noc_0`` (pixels visible in both views) or ``disp_occ_0``."""
        kind = "disp_occ_0" if occluded else "disp_noc_0"
        return self.root / folder / kind / f"{index:06d}_{STEREO_KEY_FRAME}.png"

    def calib(self, folder: str, index: int) -> Path:
        return self.root / folder / "calib_cam_to_cam" / f"{index:06d}.txt"


@dataclass(frozen=True)
class OdometryLayout:
    """The KITTI odometry tree at ``root``; ``sequence`` is the two-digit ``"09"``."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    def sequence_dir(self, sequence: str) -> Path:
        return self.root / "sequences" / sequence

    def image_dir(self, sequence: str, cam: int) -> Path:
        return self.sequence_dir(sequence) / f"image_{cam}"

    @staticmethod
    def frame_name(frame: int) -> str:
        """The file name of a frame without extension: ``%06d``."""
        return f"{frame:06d}"

    def image_stem(self, sequence: str, cam: int, frame: int) -> Path:
        return self.image_dir(sequence, cam) / self.frame_name(frame)

    def calib(self, sequence: str) -> Path:
        return self.sequence_dir(sequence) / ODOMETRY_CALIB

    def times(self, sequence: str) -> Path:
        return self.sequence_dir(sequence) / ODOMETRY_TIMES

    def poses(self, sequence: str) -> Path:
        return self.root / "poses" / f"{sequence}.txt"

"""The cameras and LiDAR of the synthetic worlds, and the calibration files that describe them.

The rig of the small world (:func:`make_rig`): cameras 2 and 3 sit 0.06 m left and 0.48 m right of
camera 0 (baseline exactly 0.54 m) at 1.65 m, with KITTI's 2011_09_26 intrinsics scaled to the native
size; rectification is the identity (``R_rect_00 = I``: the renderer produces rectified images directly).
The Velodyne sits 0.27 m behind and 0.08 m above the cameras with KITTI's near-permutation
``Tr_velo_to_cam``; 64 beams from +2° to −24.8°, no return from the sky or beyond 120 m, reflectance in
[0, 1]. Every written calibration number is rounded to its ``%e`` text before it is used for rendering,
so the files describe the images exactly.

The rigs of the KITTI-shaped world (:func:`kitti_rig`, :func:`odometry_rig`): each raw date's native
size and a calibration close to the real one (:data:`KITTI_DATES`, a non-identity ``R_rect_00``).

Pixel convention: pixel (r, c) is centred on projected coordinates (c + 1, r + 1) of the written
``P_rect`` (KITTI's 1-based devkit convention, which the evaluation recipe ``round(u) - 1`` assumes);
:attr:`Rig.K` gives the equivalent 0-based intrinsics.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from undemon.kitti.files import format_numbers
from undemon.synth.scene import rot_x, rot_y, rot_z

CAMERA_X = (0.0, 0.54, -0.06, 0.48)  # x of cameras 0..3 in the camera-0 frame (m)
CAMERA_HEIGHT = 1.65  # m
LIDAR_RANGE = 120.0  # m
LIDAR_ELEVATIONS = np.linspace(2.0, -24.8, 64)  # deg, top beam first
#: A full revolution of the 64 beams, every 0.2° (KITTI's HDL-64E turns in ~0.09° steps; the protocol
#: keeps only the points in front, x >= 0).
KITTI_LIDAR_STEP, KITTI_LIDAR_FOV = 0.2, 360.0


def _written(value: float) -> float:
    """The value as it reads back from its ``%e`` text, so rendering uses exactly the written numbers."""
    return float(f"{value:e}")


@dataclass(frozen=True)
class Rig:
    """The stereo rig and LiDAR of a dataset, with the numbers exactly as written in the calib files."""

    height: int
    width: int
    fx: float  # px
    fy: float  # px
    cx: float  # px, KITTI 1-based convention (see the module docstring)
    cy: float  # px, KITTI 1-based convention
    velo_to_cam: np.ndarray = field(repr=False)  # (4,4) velo -> rectified camera 0 (what is rendered)
    camera_x: tuple[float, float, float, float] = CAMERA_X  # x of cameras 0..3 in the camera-0 frame (m)
    #: (3,3) R_rect_00 as written (rectified = R_rect · unrectified camera 0); identity by default.
    r_rect: np.ndarray = field(default_factory=lambda: np.eye(3), repr=False)
    #: (4,4) Tr_velo_to_cam as written (velo -> unrectified camera 0); ``None`` = ``velo_to_cam``.
    tr_velo_to_cam: np.ndarray | None = field(default=None, repr=False)

    @property
    def baseline(self) -> float:
        """Distance between cameras 2 and 3 (m)."""
        return self.camera_x[3] - self.camera_x[2]

    @property
    def K(self) -> np.ndarray:
        """0-based intrinsics (3x3) of the rendered images: pixel (r, c) is centred on ray K⁻¹(c, r, 1)."""
        return np.array([[self.fx, 0.0, self.cx - 1.0], [0.0, self.fy, self.cy - 1.0], [0.0, 0.0, 1.0]])

    def P_rect(self, cam: int) -> np.ndarray:
        """Rectified projection (3x4) of camera ``cam`` from camera-0 coordinates, as written."""
        K = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
        P = np.concatenate([K, np.zeros((3, 1))], axis=1)
        P[0, 3] = _written(-self.fx * self.camera_x[cam])
        return P

    def cam_to_cam0(self, cam: int) -> np.ndarray:
        """T_cam0_cam (4x4): camera ``cam`` is camera 0 shifted along x."""
        T = np.eye(4)
        T[0, 3] = self.camera_x[cam]
        return T

    @property
    def velo_file(self) -> np.ndarray:
        """(4,4) the ``Tr_velo_to_cam`` of ``calib_velo_to_cam.txt`` (velo -> unrectified camera 0)."""
        return self.velo_to_cam if self.tr_velo_to_cam is None else self.tr_velo_to_cam

    def scaled(self, scale: float) -> Rig:
        """The same cameras rendering ``round(scale·H) x round(scale·W)`` images (pixel-centre rule, so an
        image rendered here and resized to ``H x W`` with an ``align_corners=False`` filter lines up)."""
        height, width = round(self.height * scale), round(self.width * scale)
        sx, sy = width / self.width, height / self.height
        # 1-based principal point -> 0-based, the pixel-centre rescale, back to 1-based.
        return dataclasses.replace(
            self,
            height=height,
            width=width,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx - 0.5) * sx + 0.5,
            cy=(self.cy - 0.5) * sy + 0.5,
        )


def _kitti_velo_rotation() -> np.ndarray:
    """LiDAR axes (x forward, y left, z up) to camera axes (z, -x, -y), tilted by a few mrad as in the
    real calibration."""
    permutation = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return rot_x(-0.0148) @ rot_y(0.0075) @ rot_z(0.0006) @ permutation


#: KITTI's LiDAR -> camera-0 translation (m): the scanner sits 0.27 m behind and 0.08 m above camera 0.
_VELO_T = (-4.069766e-03, -7.631618e-02, -2.717806e-01)


def make_rig(height: int, width: int) -> Rig:
    """KITTI 2011_09_26 intrinsics scaled to ``height x width`` and a KITTI-like LiDAR mounting."""
    sx, sy = width / 1242.0, height / 375.0
    velo_to_cam = np.eye(4)
    velo_to_cam[:3, :3] = np.vectorize(_written)(_kitti_velo_rotation())
    velo_to_cam[:3, 3] = _VELO_T
    return Rig(
        height=height,
        width=width,
        fx=_written(721.5377 * sx),
        fy=_written(721.5377 * sy),
        cx=_written(609.5593 * sx),
        cy=_written(172.854 * sy),
        velo_to_cam=velo_to_cam,
    )


def cam_to_cam_entries(rig: Rig) -> list[tuple[str, str]]:
    """The lines of a KITTI ``calib_cam_to_cam.txt`` for this rig (unrectified = rectified, except for
    ``R_rect_00``)."""
    size = format_numbers((rig.width, rig.height))
    entries = [("calib_time", "09-Jan-2012 13:57:47"), ("corner_dist", format_numbers([9.95e-02]))]
    for cam in range(4):
        P = rig.P_rect(cam)
        r_rect = rig.r_rect if cam == 0 else np.eye(3)
        entries += [
            (f"S_{cam:02d}", size),
            (f"K_{cam:02d}", format_numbers(P[:, :3].reshape(-1))),
            (f"D_{cam:02d}", format_numbers(np.zeros(5))),
            (f"R_{cam:02d}", format_numbers(np.eye(3).reshape(-1))),
            (f"T_{cam:02d}", format_numbers((-rig.camera_x[cam], 0.0, 0.0))),
            (f"S_rect_{cam:02d}", size),
            (f"R_rect_{cam:02d}", format_numbers(np.asarray(r_rect).reshape(-1))),
            (f"P_rect_{cam:02d}", format_numbers(P.reshape(-1))),
        ]
    return entries


def velo_to_cam_entries(rig: Rig) -> list[tuple[str, str]]:
    """The lines of a KITTI ``calib_velo_to_cam.txt``."""
    tr = rig.velo_file
    return [
        ("calib_time", "15-Mar-2012 11:37:16"),
        ("R", format_numbers(tr[:3, :3].reshape(-1))),
        ("T", format_numbers(tr[:3, 3])),
        ("delta_f", format_numbers((0.0, 0.0))),
        ("delta_c", format_numbers((0.0, 0.0))),
    ]


@dataclass(frozen=True)
class DateCamera:
    """The rectified colour cameras of one KITTI raw date, close to the real calibration.

    ``fx`` is KITTI's (docs/evaluation_protocol.md §1.1); ``cx``, ``cy`` and the camera offsets are close
    to the real ``P_rect_02``/``P_rect_03`` (cameras 2 and 3 at ``cam2_x``/``cam3_x`` of camera 0, so
    the baseline is 0.530-0.538 m, not exactly 0.54).
    """

    height: int
    width: int
    fx: float
    cx: float  # 1-based, as in P_rect
    cy: float
    cam2_x: float
    cam3_x: float


KITTI_DATES: dict[str, DateCamera] = {
    "2011_09_26": DateCamera(375, 1242, 721.5377, 609.5593, 172.8540, -0.06217, 0.47055),
    "2011_09_28": DateCamera(370, 1224, 707.0493, 604.0814, 180.5066, -0.06472, 0.47254),
    "2011_09_29": DateCamera(374, 1238, 718.3351, 600.3891, 181.5122, -0.06195, 0.46818),
    "2011_09_30": DateCamera(370, 1226, 707.0912, 601.8873, 183.1104, -0.06631, 0.47159),
    "2011_10_03": DateCamera(376, 1241, 718.8560, 607.1928, 185.2157, -0.06313, 0.46920),
}


#: KITTI odometry sequences 00-10: (raw date of its images, number of frames).
ODOMETRY_SEQUENCES: dict[int, tuple[str, int]] = {
    0: ("2011_10_03", 4541),
    1: ("2011_10_03", 1101),
    2: ("2011_10_03", 4661),
    3: ("2011_09_26", 801),
    4: ("2011_09_30", 271),
    5: ("2011_09_30", 2761),
    6: ("2011_09_30", 1101),
    7: ("2011_09_30", 1101),
    8: ("2011_09_30", 4071),
    9: ("2011_09_30", 1591),
    10: ("2011_09_30", 1201),
}


def kitti_rig(date: str) -> Rig:
    """The rig of a KITTI raw date (:data:`KITTI_DATES`) with a near-identity ``R_rect_00`` like the
    real one: the written ``Tr_velo_to_cam`` maps into the unrectified camera 0, the renderer uses
    ``R_rect_00 · Tr_velo_to_cam`` (both as written), as the LiDAR ground truth does."""
    camera = KITTI_DATES[date]
    r_rect = np.vectorize(_written)(rot_x(-0.00428) @ rot_y(-0.00745) @ rot_z(-0.00984))
    rectified = np.eye(4)
    rectified[:3, :3] = _kitti_velo_rotation()
    rectified[:3, 3] = _VELO_T
    tr = np.eye(4)
    tr[:3] = np.vectorize(_written)(r_rect.T @ rectified[:3])
    r_rect4 = np.eye(4)
    r_rect4[:3, :3] = r_rect
    return Rig(
        height=camera.height,
        width=camera.width,
        fx=camera.fx,
        fy=camera.fx,
        cx=camera.cx,
        cy=camera.cy,
        velo_to_cam=r_rect4 @ tr,
        camera_x=(0.0, 0.5372, camera.cam2_x, camera.cam3_x),
        r_rect=r_rect,
        tr_velo_to_cam=tr,
    )


def odometry_rig(sequence: int) -> Rig:
    """The rig of an odometry sequence: its raw date's cameras, rectified coordinates throughout
    (``calib.txt``'s ``Tr`` maps the LiDAR into rectified camera 0)."""
    base = kitti_rig(ODOMETRY_SEQUENCES[sequence][0])
    velo = np.eye(4)
    velo[:3] = np.vectorize(_written)(base.velo_to_cam[:3])
    return dataclasses.replace(base, velo_to_cam=velo, r_rect=np.eye(3), tr_velo_to_cam=None)


def stereo_date(index: int) -> str:
    """The raw date (image size, calibration) given to KITTI 2015 image ``index``: a fixed mix in which
    2011_09_26's 1242x375 is the most common, as in the real training set."""
    dates = ("2011_09_26", "2011_09_26", "2011_09_28", "2011_09_26", "2011_09_29", "2011_09_30", "2011_10_03")
    return dates[(index * 5 + 3) % len(dates)]

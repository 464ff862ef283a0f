"""Embedded synthetic driving world written in the real KITTI layouts and file formats.

``generate(root, preset, seed)`` renders static driving scenes (see ``synthetic_world``) with a
KITTI-like rig and writes, under ``root`` (layout in docs/design.md):

* ``raw/``: KITTI raw drives (``image_02``/``image_03`` 8-bit RGB PNG, ``velodyne_points`` float32 bin,
  ``proj_depth/groundtruth/image_02|image_03`` uint16 depth PNG = camera z·256), per-date
  ``calib_cam_to_cam.txt`` / ``calib_velo_to_cam.txt``, and ``splits/{train,val,test}_files.txt`` in the
  monodepth2 format. Test drives are disjoint from the train/val drives; train/val frames have both
  temporal neighbours in their drive.
* ``stereo_2015/training/``: KITTI 2015 stereo pairs ``image_2|image_3/NNNNNN_10.png``, ``disp_occ_0``
  (every surface pixel) and ``disp_noc_0`` (pixels also visible in the right view) as uint16 PNG =
  disparity·256 (0 = invalid), ``calib_cam_to_cam/NNNNNN.txt``, plus ``stereo_2015/test_files.txt``
  in the monodepth format. Each pair comes from its own scene, unrelated to the raw drives.
* ``odometry/``: ``sequences/XX/image_2|image_3/%06d.png``, ``calib.txt``, ``times.txt``,
  ``poses/XX.txt`` (pose of camera 0 at frame i in the camera-0 frame of frame 0, 3x4 row-major),
  ``test_files_XX.txt`` (``<seq> <frame> l``) for the test sequences 09/10 and ``train_files.txt`` /
  ``val_files.txt`` for the others.
* ``manifest.json``, written last: format version, preset, seed, sizes, counts, rig, timing.

The rig: cameras 2 and 3 sit 0.06 m left and 0.48 m right of camera 0 (baseline exactly 0.54 m) at
1.65 m, with KITTI's 2011_09_26 intrinsics scaled to the native size; rectification is the identity
(``R_rect_00 = I``: the renderer produces rectified images directly). The Velodyne sits 0.27 m behind
and 0.08 m above the cameras with KITTI's near-permutation ``Tr_velo_to_cam``; 64 beams from +2° to
−24.8°, no return from the sky or beyond 120 m, reflectance in [0, 1]. Every written calibration number
is rounded to its ``%e`` text before it is used for rendering, so the files describe the images exactly.
Pixel convention: pixel (r, c) is centred on projected coordinates (c + 1, r + 1) of the written
``P_rect`` (KITTI's 1-based devkit convention, which the evaluation recipe ``round(u) - 1`` assumes);
:attr:`Rig.K` gives the equivalent 0-based intrinsics.

Presets (native size H x W, supersampling ss x ss, LiDAR azimuth step / field of view):

=============  ===========  ==  ===================================  ==========  =====  ============
preset         H x W        ss  raw drives (frames)                  stereo      odom   LiDAR
=============  ===========  ==  ===================================  ==========  =====  ============
tiny           128 x 416    1   2 train/val (5, 5) + 1 test (4)       3 pairs     09:5   0.4° / 180°
default        160 x 512    1   4 train/val (4 x 90) + 1 test (60)   20 pairs    00:60  0.2° / 360°
                                                                                 09:60
bench_eigen    160 x 512    1   2 train/val (2 x 8) + 7 test (697)   4 pairs     09:6   0.2° / 360°
=============  ===========  ==  ===================================  ==========  =====  ============

Everything is deterministic for a seed: each drive, scene and frame draws from its own
``numpy.random.Generator`` seeded with ``(seed, world id, frame)``, so a process pool renders the same
bytes as a single process.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from undemon.data.synthetic_world import (
    World,
    build_world,
    camera_path,
    render_pinhole,
    rot_x,
    rot_y,
    rot_z,
    scan_lidar,
)
from undemon.errors import DataError

FORMAT_VERSION = 1
FRAME_RATE = 10.0  # Hz
LIDAR_RANGE = 120.0  # m
LIDAR_ELEVATIONS = np.linspace(2.0, -24.8, 64)  # deg, top beam first
DATES = ("2011_09_26", "2011_09_28", "2011_09_29", "2011_09_30", "2011_10_03")
CAMERA_X = (0.0, 0.54, -0.06, 0.48)  # x of cameras 0..3 in the camera-0 frame (m)
CAMERA_HEIGHT = 1.65  # m

# Stream ids that keep the random draws of different worlds independent.
_RAW, _ODOMETRY, _STEREO = 1000, 2000, 3000


# --------------------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Preset:
    """What one preset generates (see the table in the module docstring)."""

    height: int
    width: int
    supersample: int
    train_drives: tuple[int, ...]  # frames per train/val drive
    test_drives: tuple[int, ...]  # frames per test drive
    val_every: int  # every val_every-th interior frame of a train drive goes to val
    stereo_pairs: int
    odometry: tuple[tuple[int, int], ...]  # (sequence, frames); 9 and 10 are test sequences
    lidar_step: float  # azimuth step, deg
    lidar_fov: float  # deg, centred on the forward axis
    workers: int  # processes used to render (1 = in-process)


PRESETS: dict[str, Preset] = {
    "tiny": Preset(128, 416, 1, (5, 5), (4,), 3, 3, ((9, 5),), 0.4, 180.0, 1),
    "default": Preset(160, 512, 1, (90, 90, 90, 90), (60,), 10, 20, ((0, 60), (9, 60)), 0.2, 360.0, 2),
    "bench_eigen": Preset(
        160, 512, 1, (8, 8), (100, 100, 100, 100, 100, 100, 97), 3, 4, ((9, 6),), 0.2, 360.0, 2
    ),
}


# --------------------------------------------------------------------------------------------------
# Rig and calibration
# --------------------------------------------------------------------------------------------------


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
    velo_to_cam: np.ndarray = field(repr=False)  # (4,4) Tr_velo_to_cam (velo -> camera 0)

    @property
    def baseline(self) -> float:
        """Distance between cameras 2 and 3 (m)."""
        return CAMERA_X[3] - CAMERA_X[2]

    @property
    def K(self) -> np.ndarray:
        """0-based intrinsics (3x3) of the rendered images: pixel (r, c) is centred on ray K⁻¹(c, r, 1)."""
        return np.array([[self.fx, 0.0, self.cx - 1.0], [0.0, self.fy, self.cy - 1.0], [0.0, 0.0, 1.0]])

    def P_rect(self, cam: int) -> np.ndarray:
        """Rectified projection (3x4) of camera ``cam`` from camera-0 coordinates, as written."""
        K = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
        P = np.concatenate([K, np.zeros((3, 1))], axis=1)
        P[0, 3] = _written(-self.fx * CAMERA_X[cam])
        return P

    def cam_to_cam0(self, cam: int) -> np.ndarray:
        """T_cam0_cam (4x4): camera ``cam`` is camera 0 shifted along x."""
        T = np.eye(4)
        T[0, 3] = CAMERA_X[cam]
        return T


def make_rig(height: int, width: int) -> Rig:
    """KITTI 2011_09_26 intrinsics scaled to ``height x width`` and a KITTI-like LiDAR mounting."""
    sx, sy = width / 1242.0, height / 375.0
    # The LiDAR axes (x forward, y left, z up) map to camera (z, -x, -y), tilted by a few mrad as in
    # the real calibration.
    permutation = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    rotation = rot_x(-0.0148) @ rot_y(0.0075) @ rot_z(0.0006) @ permutation
    velo_to_cam = np.eye(4)
    velo_to_cam[:3, :3] = np.vectorize(_written)(rotation)
    velo_to_cam[:3, 3] = (-4.069766e-03, -7.631618e-02, -2.717806e-01)
    return Rig(
        height=height,
        width=width,
        fx=_written(721.5377 * sx),
        fy=_written(721.5377 * sy),
        cx=_written(609.5593 * sx),
        cy=_written(172.854 * sy),
        velo_to_cam=velo_to_cam,
    )


def _fmt(values: Iterable[float], spec: str = "e") -> str:
    return " ".join(format(float(v), spec) for v in values)


def cam_to_cam_entries(rig: Rig) -> list[tuple[str, str]]:
    """The lines of a KITTI ``calib_cam_to_cam.txt`` for this rig (unrectified = rectified here)."""
    size = _fmt((rig.width, rig.height))
    entries = [("calib_time", "09-Jan-2012 13:57:47"), ("corner_dist", _fmt([9.95e-02]))]
    for cam in range(4):
        P = rig.P_rect(cam)
        entries += [
            (f"S_{cam:02d}", size),
            (f"K_{cam:02d}", _fmt(P[:, :3].reshape(-1))),
            (f"D_{cam:02d}", _fmt(np.zeros(5))),
            (f"R_{cam:02d}", _fmt(np.eye(3).reshape(-1))),
            (f"T_{cam:02d}", _fmt((-CAMERA_X[cam], 0.0, 0.0))),
            (f"S_rect_{cam:02d}", size),
            (f"R_rect_{cam:02d}", _fmt(np.eye(3).reshape(-1))),
            (f"P_rect_{cam:02d}", _fmt(P.reshape(-1))),
        ]
    return entries


def velo_to_cam_entries(rig: Rig) -> list[tuple[str, str]]:
    """The lines of a KITTI ``calib_velo_to_cam.txt``."""
    return [
        ("calib_time", "15-Mar-2012 11:37:16"),
        ("R", _fmt(rig.velo_to_cam[:3, :3].reshape(-1))),
        ("T", _fmt(rig.velo_to_cam[:3, 3])),
        ("delta_f", _fmt((0.0, 0.0))),
        ("delta_c", _fmt((0.0, 0.0))),
    ]


# --------------------------------------------------------------------------------------------------
# Atomic format writers
# --------------------------------------------------------------------------------------------------


def _atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Run ``write`` on a temporary name beside ``path`` and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically."""
    _atomic(path, lambda p: p.write_text(text))


def write_calib_file(path: Path, entries: Sequence[tuple[str, str]]) -> None:
    """KITTI calibration text: one ``key: value`` line per entry."""
    write_text(path, "".join(f"{key}: {value}\n" for key, value in entries))


def write_rgb_png(path: Path, image: np.ndarray) -> None:
    """8-bit RGB PNG from an (H,W,3) uint8 array."""
    _atomic(path, lambda p: Image.fromarray(image, "RGB").save(p, format="PNG", compress_level=3))


def encode_uint16(values: np.ndarray) -> np.ndarray:
    """KITTI's uint16 encoding of disparity or depth (H,W): round(value·256) clipped to 1..65535;
    0, negative and non-finite values (invalid) become 0."""
    valid = np.isfinite(values) & (values > 0)
    scaled = np.where(valid, np.round(np.where(valid, values, 0.0) * 256.0), 0.0)
    return np.where(valid, np.clip(scaled, 1, 65535), 0).astype(np.uint16)


def write_uint16_png(path: Path, values: np.ndarray) -> None:
    """16-bit grayscale PNG of ``encode_uint16(values)`` (H,W) (disparity or depth, 0 = invalid)."""
    encoded = encode_uint16(values)
    _atomic(path, lambda p: Image.fromarray(encoded).save(p, format="PNG", compress_level=3))


def write_velodyne_bin(path: Path, points: np.ndarray) -> None:
    """KITTI Velodyne scan: (N,4) points x, y, z, reflectance as little-endian float32."""
    data = np.ascontiguousarray(points, dtype="<f4").tobytes()
    _atomic(path, lambda p: p.write_bytes(data))


def write_matrix_lines(path: Path, rows: Iterable[Iterable[float]], spec: str = "e") -> None:
    """One line of space-separated floats per row (KITTI poses, times)."""
    write_text(path, "".join(_fmt(row, spec) + "\n" for row in rows))


# --------------------------------------------------------------------------------------------------
# Drives and frames
# --------------------------------------------------------------------------------------------------


def make_drive(seed: int, world_id: int, n_frames: int) -> tuple[World, np.ndarray]:
    """The world and camera-0 poses ``T_world_cam0`` (n,4,4) of one drive, sequence or stereo scene."""
    rng = np.random.default_rng([seed, world_id])
    z_start = float(rng.uniform(0.0, 1000.0))
    path_rng = np.random.default_rng([seed, world_id, 1])
    world = build_world(rng, z_start - 40.0, z_start + 1.7 * n_frames + 260.0)
    return world, camera_path(path_rng, world.road, n_frames, z_start)


def sequence_world(seed: int, kind: str, index: int, n_frames: int) -> tuple[World, np.ndarray]:
    """World and camera-0 poses ``T_world_cam0`` (n,4,4) behind a generated sequence, to re-render it.

    ``kind`` is ``"raw"`` (index = position of the drive in the preset's train + test drives, 0-based),
    ``"odometry"`` (index = sequence number) or ``"stereo"`` (index = pair number, n_frames = 1).
    """
    offsets = {"raw": _RAW, "odometry": _ODOMETRY, "stereo": _STEREO}
    if kind not in offsets:
        raise ValueError(f"kind must be one of {', '.join(offsets)}, got {kind!r}")
    return make_drive(seed, offsets[kind] + index, n_frames)


def render_frame(
    world: World, pose: np.ndarray, rig: Rig, supersample: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free image of a camera at ``pose`` (4x4 T_world_cam) with the rig's intrinsics.

    Returns (rgb (H,W,3) float32 in [0, 1], display-encoded; depth (H,W) float32 camera z in m, inf for
    the sky).
    """
    radiance, depth = render_pinhole(
        world, pose, rig.fx, rig.fy, rig.cx, rig.cy, rig.height, rig.width, supersample
    )
    return _encode(radiance), depth


def _encode(radiance: np.ndarray) -> np.ndarray:
    """Linear radiance to display values in [0, 1] (gamma 2.2)."""
    return np.clip(radiance, 0.0, 1.0) ** np.float32(1 / 2.2)


def _sensor(rgb: np.ndarray, gain: float, rng: np.random.Generator) -> np.ndarray:
    """Exposure gain, mild Gaussian read noise and 8-bit quantisation: (H,W,3) float -> uint8."""
    noisy = rgb * np.float32(gain) + rng.normal(0.0, 0.008, rgb.shape).astype(np.float32)
    return np.round(np.clip(noisy, 0.0, 1.0) * 255.0).astype(np.uint8)


@dataclass(frozen=True)
class _Frame:
    """Both views of one frame, as written."""

    left: np.ndarray  # (H,W,3) uint8
    right: np.ndarray  # (H,W,3) uint8
    depth_left: np.ndarray  # (H,W) float32, inf = sky
    depth_right: np.ndarray  # (H,W) float32


def _render_stereo(world: World, pose0: np.ndarray, rig: Rig, ss: int, rng: np.random.Generator) -> _Frame:
    """Render cameras 2 and 3 of camera-0 pose ``pose0`` (4x4) with per-frame exposure jitter."""
    exposure = float(np.exp(rng.normal(0.0, 0.02)))
    views = []
    for cam in (2, 3):
        rgb, depth = render_frame(world, pose0 @ rig.cam_to_cam0(cam), rig, ss)
        views.append((_sensor(rgb, exposure * float(np.exp(rng.normal(0.0, 0.005))), rng), depth))
    return _Frame(views[0][0], views[1][0], views[0][1], views[1][1])


def stereo_disparities(
    depth_left: np.ndarray, depth_right: np.ndarray, fx: float, baseline: float, tolerance: float = 0.03
) -> tuple[np.ndarray, np.ndarray]:
    """KITTI 2015 ground truth from both views' depth (H,W) (inf = sky).

    Returns (disp_occ, disp_noc) (H,W) float32 in px, 0 = invalid: occ holds every surface pixel of the
    left view; noc keeps those whose match ``x - d`` in the right view lies inside the image and sees the
    same surface (right depth at one of the two neighbouring pixels within ``tolerance``, relative).
    """
    finite = np.isfinite(depth_left)
    disp = np.where(finite, fx * baseline / np.where(finite, depth_left, 1.0), 0.0).astype(np.float32)
    height, width = depth_left.shape
    x_right = np.arange(width, dtype=np.float32)[None, :] - disp
    rows = np.broadcast_to(np.arange(height)[:, None], disp.shape)
    z_left = np.where(finite, depth_left, 0.0)
    visible = np.zeros(disp.shape, dtype=bool)
    for col in (np.floor(x_right), np.ceil(x_right)):
        inside = (col >= 0) & (col <= width - 1)
        z_right = depth_right[rows, np.clip(col, 0, width - 1).astype(np.int64)]
        # inf (sky) on the right compares as a mismatch; the sky on the left is excluded below.
        with np.errstate(invalid="ignore"):
            visible |= inside & (np.abs(z_right - z_left) <= tolerance * z_left)
    noc = np.where(finite & visible & (x_right >= 0), disp, 0.0).astype(np.float32)
    return disp, noc


def _depth_or_none(depth: np.ndarray) -> np.ndarray:
    """Depth map with 0 for the sky (the PNG convention for 'no ground truth')."""
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


@dataclass(frozen=True)
class _Job:
    """Frames [start, stop) of one drive / sequence / stereo scene; picklable for the process pool."""

    kind: str  # "raw" | "odometry" | "stereo"
    world_id: int
    n_frames: int
    start: int
    stop: int
    out: str  # drive folder, sequence folder or stereo_2015/training
    name: int = 0  # stereo pair index


def _run_job(job: _Job, seed: int, preset_name: str) -> None:
    """Render and write the frames of one job (runs in a worker process or inline)."""
    preset = PRESETS[preset_name]
    rig = make_rig(preset.height, preset.width)
    world, poses = make_drive(seed, job.world_id, job.n_frames)
    out = Path(job.out)
    for i in range(job.start, job.stop):
        rng = np.random.default_rng([seed, job.world_id, i, 2])
        frame = _render_stereo(world, poses[i], rig, preset.supersample, rng)
        if job.kind == "raw":
            for cam, image, depth in ((2, frame.left, frame.depth_left), (3, frame.right, frame.depth_right)):
                write_rgb_png(out / f"image_0{cam}" / "data" / f"{i:010d}.png", image)
                write_uint16_png(
                    out / "proj_depth" / "groundtruth" / f"image_0{cam}" / f"{i:010d}.png",
                    _depth_or_none(depth),
                )
            velo_pose = poses[i] @ rig.velo_to_cam
            scan = scan_lidar(
                world, velo_pose, LIDAR_ELEVATIONS, preset.lidar_step, preset.lidar_fov, LIDAR_RANGE
            )
            write_velodyne_bin(out / "velodyne_points" / "data" / f"{i:010d}.bin", scan)
        elif job.kind == "odometry":
            write_rgb_png(out / "image_2" / f"{i:06d}.png", frame.left)
            write_rgb_png(out / "image_3" / f"{i:06d}.png", frame.right)
        else:
            name = f"{job.name:06d}_10.png"
            write_rgb_png(out / "image_2" / name, frame.left)
            write_rgb_png(out / "image_3" / name, frame.right)
            occ, noc = stereo_disparities(frame.depth_left, frame.depth_right, rig.fx, rig.baseline)
            write_uint16_png(out / "disp_occ_0" / name, occ)
            write_uint16_png(out / "disp_noc_0" / name, noc)


def _run_job_star(args: tuple[_Job, int, str]) -> None:
    _run_job(*args)


# --------------------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Drive:
    date: str
    number: int
    n_frames: int
    world_id: int

    @property
    def folder(self) -> str:
        return f"{self.date}/{self.date}_drive_{self.number:04d}_sync"


def _plan_drives(preset: Preset) -> tuple[list[_Drive], list[_Drive]]:
    """Train/val drives and test drives: dates cycle through KITTI's, numbers are unique."""
    drives = [
        _Drive(DATES[k % len(DATES)], k + 1, n, _RAW + k)
        for k, n in enumerate(preset.train_drives + preset.test_drives)
    ]
    return drives[: len(preset.train_drives)], drives[len(preset.train_drives) :]


def _split_lines(preset: Preset, train: list[_Drive], test: list[_Drive]) -> dict[str, list[str]]:
    """monodepth2 split lines; train/val skip each drive's first and last frame (no t-1 / t+1)."""
    lines: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for drive in train:
        for i in range(1, drive.n_frames - 1):
            split = "val" if i % preset.val_every == 0 else "train"
            lines[split].append(f"{drive.folder} {i} l")
    for drive in test:
        lines["test"] += [f"{drive.folder} {i:010d} l" for i in range(drive.n_frames)]
    return lines


def _jobs(preset: Preset, tmp: Path, train: list[_Drive], test: list[_Drive], chunk: int) -> list[_Job]:
    jobs = []
    for drive in train + test:
        out = str(tmp / "raw" / drive.folder)
        jobs += [
            _Job("raw", drive.world_id, drive.n_frames, s, min(s + chunk, drive.n_frames), out)
            for s in range(0, drive.n_frames, chunk)
        ]
    for seq, n in preset.odometry:
        out = str(tmp / "odometry" / "sequences" / f"{seq:02d}")
        jobs += [_Job("odometry", _ODOMETRY + seq, n, s, min(s + chunk, n), out) for s in range(0, n, chunk)]
    training = str(tmp / "stereo_2015" / "training")
    jobs += [_Job("stereo", _STEREO + k, 1, 0, 1, training, k) for k in range(preset.stereo_pairs)]
    return jobs


def _write_metadata(
    preset: Preset, seed: int, tmp: Path, rig: Rig, train: list[_Drive], test: list[_Drive]
) -> dict[str, int]:
    """Calibration, split files, odometry poses/times; returns the split sizes."""
    cam_entries, velo_entries = cam_to_cam_entries(rig), velo_to_cam_entries(rig)
    for date in sorted({d.date for d in train + test}):
        write_calib_file(tmp / "raw" / date / "calib_cam_to_cam.txt", cam_entries)
        write_calib_file(tmp / "raw" / date / "calib_velo_to_cam.txt", velo_entries)
    lines = _split_lines(preset, train, test)
    for split, split_lines in lines.items():
        write_text(tmp / "raw" / "splits" / f"{split}_files.txt", "".join(f"{x}\n" for x in split_lines))

    stereo = tmp / "stereo_2015"
    for k in range(preset.stereo_pairs):
        write_calib_file(stereo / "training" / "calib_cam_to_cam" / f"{k:06d}.txt", cam_entries)
    write_text(
        stereo / "test_files.txt",
        "".join(
            f"training/image_2/{k:06d}_10.png training/image_3/{k:06d}_10.png\n"
            for k in range(preset.stereo_pairs)
        ),
    )

    odometry = tmp / "odometry"
    calib = [(f"P{c}", _fmt(rig.P_rect(c).reshape(-1), ".12e")) for c in range(4)]
    calib.append(("Tr", _fmt(rig.velo_to_cam[:3].reshape(-1), ".12e")))
    odo_lines: dict[str, list[str]] = {"train": [], "val": []}
    for seq, n in preset.odometry:
        seq_dir = odometry / "sequences" / f"{seq:02d}"
        write_calib_file(seq_dir / "calib.txt", calib)
        rng = np.random.default_rng([seed, _ODOMETRY + seq, 3])
        # KITTI's timestamps are not exactly 0.1 s apart: a few ms of jitter.
        times = np.concatenate([[0.0], np.cumsum(1.0 / FRAME_RATE + rng.uniform(-0.003, 0.003, n - 1))])
        write_matrix_lines(seq_dir / "times.txt", times[:, None])
        _, poses = make_drive(seed, _ODOMETRY + seq, n)
        relative = np.linalg.inv(poses[0]) @ poses
        write_matrix_lines(odometry / "poses" / f"{seq:02d}.txt", relative[:, :3].reshape(n, 12))
        if seq in (9, 10):
            write_text(odometry / f"test_files_{seq:02d}.txt", "".join(f"{seq} {i} l\n" for i in range(n)))
        else:
            for i in range(1, n - 1):
                odo_lines["val" if i % preset.val_every == 0 else "train"].append(f"{seq} {i} l")
    if any(odo_lines.values()):
        for split, split_lines in odo_lines.items():
            write_text(odometry / f"{split}_files.txt", "".join(f"{x}\n" for x in split_lines))
    sizes = {f"raw_{k}": len(v) for k, v in lines.items()}
    sizes.update({f"odometry_{k}": len(v) for k, v in odo_lines.items()})
    return sizes


def _tree_size(root: Path) -> dict[str, dict[str, int]]:
    """Number of files and bytes per top-level folder (raw, stereo_2015, odometry)."""
    sizes: dict[str, dict[str, int]] = {}
    for top in sorted(p for p in root.iterdir() if p.is_dir()):
        files = [p for p in top.rglob("*") if p.is_file()]
        sizes[top.name] = {"files": len(files), "bytes": sum(p.stat().st_size for p in files)}
    return sizes


def read_manifest(root: str | Path) -> dict:
    """The manifest of a generated dataset (raises DataError when missing or unreadable)."""
    path = Path(root) / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(path, "missing: not a generated synthetic dataset") from None
    except (OSError, ValueError) as exc:
        raise DataError(path, f"unreadable manifest ({exc})") from None
    if not isinstance(manifest, dict) or not manifest.get("complete"):
        raise DataError(path, "not a complete synthetic-dataset manifest")
    return manifest


def load_rig(root: str | Path) -> Rig:
    """The rig (intrinsics as written in P_rect, baseline, Tr_velo_to_cam) of a generated dataset."""
    manifest = read_manifest(root)
    height, width = manifest["native_size"]
    return make_rig(height, width)


def _matches(manifest: dict, preset: str, seed: int) -> bool:
    return (manifest.get("preset"), manifest.get("seed"), manifest.get("format_version")) == (
        preset,
        seed,
        FORMAT_VERSION,
    )


def generate(root: str | Path, preset: str = "default", seed: int = 0, workers: int | None = None) -> Path:
    """Generate the synthetic world under ``root`` unless it is already there; returns ``root``.

    Idempotent: a complete dataset of the same preset, seed and format version is returned untouched;
    one of another preset/seed raises :class:`DataError`, as does a non-empty ``root`` without a manifest.
    Otherwise everything is written into a temporary folder beside ``root`` that is renamed into place
    once complete (the manifest last), so ``root`` never holds a partial tree. ``workers`` overrides the
    preset's process count.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    root = Path(root)
    manifest_path = root / "manifest.json"
    if manifest_path.exists():
        manifest = read_manifest(root)
        if not _matches(manifest, preset, seed):
            raise DataError(
                manifest_path,
                (
                    f"holds preset '{manifest.get('preset')}' seed {manifest.get('seed')} (format "
                    f"{manifest.get('format_version')}), not preset '{preset}' seed {seed} (format "
                    f"{FORMAT_VERSION}); use another output folder or delete this one"
                ),
            )
        return root
    if root.exists() and any(root.iterdir()):
        raise DataError(root, "exists, is not empty and has no manifest.json; refusing to write into it")

    started = time.perf_counter()
    spec = PRESETS[preset]
    rig = make_rig(spec.height, spec.width)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    try:
        train, test = _plan_drives(spec)
        n_workers = spec.workers if workers is None else workers
        jobs = _jobs(spec, tmp, train, test, chunk=15)
        if n_workers > 1:
            # spawn: a forked child of a process that already runs torch/OpenMP threads can deadlock.
            with multiprocessing.get_context("spawn").Pool(n_workers) as pool:
                for _ in pool.imap_unordered(_run_job_star, [(job, seed, preset) for job in jobs]):
                    pass
        else:
            for job in jobs:
                _run_job(job, seed, preset)
        split_sizes = _write_metadata(spec, seed, tmp, rig, train, test)
        manifest = {
            "format_version": FORMAT_VERSION,
            "generator": "undemon.data.synthetic",
            "preset": preset,
            "seed": seed,
            "complete": True,
            "native_size": [spec.height, spec.width],
            "preset_spec": asdict(spec),
            "counts": {
                "raw_train_drives": len(train),
                "raw_test_drives": len(test),
                "raw_frames": sum(d.n_frames for d in train + test),
                **split_sizes,
                "stereo_2015_pairs": spec.stereo_pairs,
                "odometry_sequences": {f"{s:02d}": n for s, n in spec.odometry},
            },
            "rig": {
                "baseline": rig.baseline,
                "fx": rig.fx,
                "fy": rig.fy,
                "cx": rig.cx,
                "cy": rig.cy,
                "camera_height": CAMERA_HEIGHT,
                "pixel_convention": "kitti-1-based",
            },
            "size": _tree_size(tmp),
            "generation_seconds": round(time.perf_counter() - started, 2),
        }
        write_text(tmp / "manifest.json", json.dumps(manifest, indent=2) + "\n")
        if root.exists():
            root.rmdir()  # empty (checked above)
        os.rename(tmp, root)
    except OSError:
        # Another process may have finished the same dataset first: that is a success.
        if manifest_path.exists() and _matches(read_manifest(root), preset, seed):
            shutil.rmtree(tmp, ignore_errors=True)
            return root
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root

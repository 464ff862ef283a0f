"""Sensors of the synthetic worlds: a supersampled pinhole camera, a spinning multi-beam LiDAR, and the
rig's stereo frames (exposure, read noise and 8-bit quantisation) with their KITTI 2015 disparities.

Pixel convention: a pinhole camera with projection ``P = K [I | t]`` renders pixel (row r, column c)
through the projected coordinate ``(u, v) = (c + 1, r + 1)``, i.e. the KITTI devkit's 1-based convention
that the evaluation recipe ``index = round(u) - 1`` assumes. A 0-based consumer uses ``cx - 1, cy - 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from undemon.synth.raycast import cast
from undemon.synth.rig import LIDAR_ELEVATIONS, LIDAR_RANGE, Rig
from undemon.synth.scene import World
from undemon.synth.shading import lidar_reflectance, shade


def render_pinhole(
    world: World,
    pose: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    height: int,
    width: int,
    ss: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Render a rectified pinhole camera at ``pose`` (4x4 T_world_cam).

    ``cx, cy`` follow the KITTI 1-based convention (module docstring). Each pixel averages ``ss`` x
    ``ss`` rays. Returns linear radiance (H,W,3) float32 and camera-z depth (H,W) float32, inf for sky.
    For depth, a pixel whose rays all hit the same face gets the mean of their inverse depths (exactly
    the pixel-centre depth on a plane); a pixel straddling an edge gets its nearest surface.
    """
    sub = (np.arange(ss, dtype=np.float64) + 0.5) / ss - 0.5
    cols = (np.arange(width)[:, None] + sub).reshape(-1) + 1.0  # 1-based projected coordinates
    rows = (np.arange(height)[:, None] + sub).reshape(-1) + 1.0
    col_u, row_v = (cols - cx) / fx, (rows - cy) / fy
    dirs = np.empty((rows.size, cols.size, 3), dtype=np.float32)
    dirs[..., 0] = col_u[None, :]
    dirs[..., 1] = row_v[:, None]
    dirs[..., 2] = 1.0
    rot, origin = pose[:3, :3], pose[:3, 3]
    hits = cast(world, origin, rot, dirs, col_u, row_v)
    radiance = shade(world, hits, origin, dirs @ rot.T.astype(np.float32), 1.0 / (fx * ss))
    radiance = radiance.reshape(height, ss, width, ss, 3).mean(axis=(1, 3))

    def blocks(a: np.ndarray) -> np.ndarray:
        return a.reshape(height, ss, width, ss).transpose(0, 2, 1, 3).reshape(height, width, ss * ss)

    t = blocks(hits.t)
    surface = blocks(hits.obj.astype(np.int64) * 8 + hits.face)
    same = (surface == surface[..., :1]).all(-1)
    with np.errstate(divide="ignore"):
        depth = np.where(same, 1.0 / np.mean(1.0 / t, axis=-1), t.min(-1))
    return radiance.astype(np.float32), depth.astype(np.float32)


def scan_lidar(
    world: World,
    pose: np.ndarray,
    elevations_deg: np.ndarray,
    azimuth_step_deg: float,
    fov_deg: float,
    max_range: float,
) -> np.ndarray:
    """A spinning multi-beam LiDAR at ``pose`` (4x4 T_world_velo; velo frame x forward, y left, z up).

    Beams at ``elevations_deg`` (B,), azimuths every ``azimuth_step_deg`` over ``fov_deg`` centred on
    the forward axis. Returns (N,4) float32 points ``x, y, z, reflectance`` in the velo frame: no return
    from the sky or beyond ``max_range`` metres.
    """
    # Sectors of <= 45 deg keep every ray in front of its frame and the culling blocks tight.
    n_sectors = int(np.ceil(fov_deg / 45.0))
    sector = np.deg2rad(fov_deg / n_sectors)
    n_cols = round(np.rad2deg(sector) / azimuth_step_deg)
    step = sector / n_cols
    # Azimuths inside a sector run from left to right so that x/z = -tan(alpha) ascends.
    alpha = sector / 2 - step * (np.arange(n_cols) + 0.5)
    elev = np.deg2rad(np.asarray(elevations_deg, dtype=np.float64))
    dirs = np.empty((elev.size, n_cols, 3), dtype=np.float32)
    dirs[..., 0] = -np.cos(elev)[:, None] * np.sin(alpha)[None, :]
    dirs[..., 1] = -np.sin(elev)[:, None]
    dirs[..., 2] = np.cos(elev)[:, None] * np.cos(alpha)[None, :]
    origin = pose[:3, 3]
    points = []
    for k in range(n_sectors):
        centre = -np.deg2rad(fov_deg) / 2 + (k + 0.5) * sector
        forward = np.array([np.cos(centre), np.sin(centre), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        velo_from_sector = np.stack([np.cross(down, forward), down, forward], axis=1)
        rot = pose[:3, :3] @ velo_from_sector
        hits = cast(world, origin, rot, dirs, -np.tan(alpha), -np.tan(elev), 1.0 / np.cos(alpha))
        keep = hits.t < max_range
        if not keep.any():
            continue
        distance = hits.t[keep]
        world_points = origin + distance[:, None] * (dirs[keep] @ rot.T.astype(np.float32))
        reflect = lidar_reflectance(world, hits.obj[keep], world_points, distance)
        xyz = distance[:, None] * (dirs[keep] @ velo_from_sector.T.astype(np.float32))
        points.append(np.concatenate([xyz, reflect[:, None]], axis=1))
    if not points:
        return np.zeros((0, 4), dtype=np.float32)
    return np.concatenate(points).astype(np.float32)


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
class StereoFrame:
    """Both views of one frame, as written."""

    left: np.ndarray  # (H,W,3) uint8
    right: np.ndarray  # (H,W,3) uint8
    depth_left: np.ndarray  # (H,W) float32, inf = sky
    depth_right: np.ndarray  # (H,W) float32


def render_stereo(
    world: World, pose0: np.ndarray, rig: Rig, ss: int, rng: np.random.Generator
) -> StereoFrame:
    """Render cameras 2 and 3 of camera-0 pose ``pose0`` (4x4) with per-frame exposure jitter."""
    exposure = float(np.exp(rng.normal(0.0, 0.02)))
    views = []
    for cam in (2, 3):
        rgb, depth = render_frame(world, pose0 @ rig.cam_to_cam0(cam), rig, ss)
        views.append((_sensor(rgb, exposure * float(np.exp(rng.normal(0.0, 0.005))), rng), depth))
    return StereoFrame(views[0][0], views[1][0], views[0][1], views[1][1])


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


def _resize_linear(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Bilinear ``align_corners=False`` resize of ``(h,w,c)`` float32 to ``(height,width,c)``."""

    def weights(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0.0, n_in - 1)
        i0 = np.floor(x).astype(np.int64)
        return i0, np.minimum(i0 + 1, n_in - 1), (x - i0).astype(np.float32)

    if image.shape[:2] == (height, width):
        return image
    r0, r1, wr = weights(image.shape[0], height)
    rows = image[r0] * (1 - wr)[:, None, None] + image[r1] * wr[:, None, None]
    c0, c1, wc = weights(image.shape[1], width)
    return rows[:, c0] * (1 - wc)[None, :, None] + rows[:, c1] * wc[None, :, None]


def _resize_nearest(values: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest resize (the source pixel holding each output pixel centre) of an ``(h,w)`` map."""
    rows = np.minimum(
        ((np.arange(height) + 0.5) * values.shape[0] / height).astype(np.int64), values.shape[0] - 1
    )
    cols = np.minimum(
        ((np.arange(width) + 0.5) * values.shape[1] / width).astype(np.int64), values.shape[1] - 1
    )
    return values[rows[:, None], cols[None, :]]


def render_native(
    world: World, pose0: np.ndarray, rig: Rig, render_scale: float, rng: np.random.Generator
) -> StereoFrame:
    """Both views at the rig's native size, rendered at ``render_scale`` of it and resized (bilinear for
    the images, before the sensor noise so the noise is per native pixel; nearest for the depth)."""
    render = rig.scaled(render_scale) if render_scale != 1.0 else rig
    exposure = float(np.exp(rng.normal(0.0, 0.02)))
    views = []
    for cam in (2, 3):
        rgb, depth = render_frame(world, pose0 @ rig.cam_to_cam0(cam), render, 1)
        rgb = _resize_linear(rgb, rig.height, rig.width)
        if render is not rig:
            depth = _resize_nearest(depth, rig.height, rig.width)
        views.append((_sensor(rgb, exposure * float(np.exp(rng.normal(0.0, 0.005))), rng), depth))
    return StereoFrame(views[0][0], views[1][0], views[0][1], views[1][1])


def scan_rig_lidar(world: World, pose0: np.ndarray, rig: Rig, step_deg: float, fov_deg: float) -> np.ndarray:
    """The rig's Velodyne scan at camera-0 pose ``pose0`` (4x4 T_world_cam0): (N,4) float32 ``x, y, z,
    reflectance`` in the velo frame, 64 beams every ``step_deg`` over ``fov_deg`` (see :func:`scan_lidar`)."""
    return scan_lidar(world, pose0 @ rig.velo_to_cam, LIDAR_ELEVATIONS, step_deg, fov_deg, LIDAR_RANGE)

"""The scene of one synthetic drive: a procedural static street and the camera path through it.

The world frame has x right, y down, z forward (like the KITTI camera) with the ground plane at y = 0.
A drive follows a gently curving road whose centre line is ``x = road_x(z)``; along it stand building
blocks (boxes set back at varied distances, with gaps), parked cars (a body box plus a cabin box) and
thin poles. Everything that is not hit within ``GROUND_RANGE`` is sky at infinity. Rays are cast into
it by :mod:`undemon.synth.raycast` and coloured by :mod:`undemon.synth.shading`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GROUND_RANGE = 250.0  # m; the ground ends here (hidden by haze) so the depth stays in the uint16 PNG range
LANE_WIDTH = 3.4  # m; the ego car drives in the right lane, parked cars stand beyond it

KIND_SKY, KIND_GROUND, KIND_BUILDING, KIND_CAR, KIND_POLE = -1, 0, 1, 2, 3


def rot_y(angle: float | np.ndarray) -> np.ndarray:
    """Rotation about the (downward) y axis; ``rot_y(a) @ (0, 0, 1) = (sin a, 0, cos a)``: (…,3,3)."""
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2
    )


def rot_x(angle: float) -> np.ndarray:
    """Rotation about the x axis (pitch): 3x3."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation about the z axis (roll): 3x3."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Road:
    """Centre line ``x(z) = sum_k amp_k sin(2 pi z / wavelength_k + phase_k)`` and the road cross-section."""

    amp: np.ndarray  # (K,) m
    wavelength: np.ndarray  # (K,) m
    phase: np.ndarray  # (K,) rad
    half_width: float  # m, kerb to centre line (driving lane LANE_WIDTH, then parking)
    sidewalk: float  # m, width of the pavement beyond the kerb

    def x(self, z: np.ndarray) -> np.ndarray:
        """Centre-line x at forward coordinate z: same shape as z."""
        w = 2 * np.pi / self.wavelength
        return np.sum(self.amp * np.sin(np.multiply.outer(z, w) + self.phase), axis=-1)

    def slope(self, z: np.ndarray) -> np.ndarray:
        """dx/dz of the centre line: same shape as z."""
        w = 2 * np.pi / self.wavelength
        return np.sum(self.amp * w * np.cos(np.multiply.outer(z, w) + self.phase), axis=-1)


@dataclass(frozen=True)
class Boxes:
    """N oriented boxes standing on the ground; local frame x lateral, y down, z along the road."""

    center: np.ndarray  # (N,3) world position of the box centre
    rot: np.ndarray  # (N,3,3) local-to-world rotation
    half: np.ndarray  # (N,3) half extents along the local axes
    kind: np.ndarray  # (N,) int, KIND_BUILDING | KIND_CAR | KIND_POLE
    color: np.ndarray  # (N,3) base albedo
    param: np.ndarray  # (N,4) texture parameters, meaning depends on the kind (see _box_albedo)
    key: np.ndarray  # (N,) uint32 texture hash key

    def corners(self) -> np.ndarray:
        """World coordinates of the 8 corners, corner i has local signs from the bits of i: (N,8,3)."""
        bits = (np.arange(8)[:, None] >> np.arange(3)) & 1  # (8,3)
        local = (2.0 * bits - 1.0)[None] * self.half[:, None, :]  # (N,8,3)
        return self.center[:, None, :] + np.einsum("nij,nkj->nki", self.rot, local)


@dataclass(frozen=True)
class World:
    """One drive's static scene plus its lighting."""

    road: Road
    boxes: Boxes
    sun: np.ndarray  # (3,) unit vector towards the sun (world frame, y down so sun[1] < 0)
    sky_zenith: np.ndarray  # (3,) linear RGB
    sky_horizon: np.ndarray  # (3,) linear RGB
    key: int  # hash key of the ground and sky textures


def _append_box(
    out: dict[str, list],
    road: Road,
    z: float,
    lateral: float,
    half: tuple[float, float, float],
    kind: int,
    color: np.ndarray,
    param: tuple[float, float, float, float],
    key: int,
    lift: float = 0.0,
) -> None:
    """Add a box centred on the road normal at forward z, ``lateral`` m right of the centre line."""
    yaw = float(np.arctan(road.slope(np.array(z))))
    rot = rot_y(yaw)
    center = np.array([float(road.x(np.array(z))), -half[1] - lift, z]) + rot[:, 0] * lateral
    out["center"].append(center)
    out["rot"].append(rot)
    out["half"].append(half)
    out["kind"].append(kind)
    out["color"].append(color)
    out["param"].append(param)
    out["key"].append(key)


def build_world(rng: np.random.Generator, z_min: float, z_max: float) -> World:
    """Draw a drive's road, buildings, parked cars and poles between forward coordinates z_min..z_max (m)."""
    road = Road(
        amp=rng.uniform(4.0, 14.0, 2) * rng.choice([-1.0, 1.0], 2),
        wavelength=rng.uniform(250.0, 600.0, 2),
        phase=rng.uniform(0.0, 2 * np.pi, 2),
        half_width=float(rng.uniform(5.6, 6.6)),  # a 3.4 m lane each way plus a parking strip
        sidewalk=float(rng.uniform(1.8, 3.5)),
    )
    out: dict[str, list] = {k: [] for k in ("center", "rot", "half", "kind", "color", "param", "key")}
    kerb = road.half_width
    for side in (-1.0, 1.0):
        # Building blocks: a facade line per block at a varied setback, with occasional gaps.
        z = z_min - rng.uniform(0.0, 20.0)
        while z < z_max:
            length = rng.uniform(7.0, 28.0)
            if rng.random() < 0.8:
                setback = kerb + road.sidewalk + rng.uniform(0.0, 1.0) + rng.exponential(4.0)
                depth = rng.uniform(6.0, 14.0)
                height = rng.uniform(5.0, 22.0)
                style = float(rng.integers(0, 2))  # 0 = brick, 1 = plaster
                base = rng.uniform(0.25, 0.75, 3) * np.array([1.0, 0.85, 0.7]) ** rng.uniform(0, 2)
                win_dx, win_dy = rng.uniform(2.2, 4.0), rng.uniform(2.8, 3.6)
                _append_box(
                    out,
                    road,
                    z + length / 2,
                    side * (setback + depth / 2),
                    (depth / 2, height / 2, length / 2),
                    KIND_BUILDING,
                    base,
                    (style, win_dx, win_dy, rng.uniform(0.35, 0.6)),
                    int(rng.integers(1 << 31)),
                )
            z += length + (rng.uniform(2.0, 14.0) if rng.random() < 0.45 else 0.05)
        # Parked cars along the kerb: a body and a narrower cabin on top.
        z = z_min + rng.uniform(0.0, 10.0)
        while z < z_max:
            if rng.random() < 0.55:
                length, width = rng.uniform(3.8, 4.8), rng.uniform(1.65, 1.9)
                lateral = side * (kerb - width / 2 - rng.uniform(0.15, 0.35))
                paint = rng.uniform(0.05, 0.9, 3) ** rng.uniform(0.7, 1.5)
                key = int(rng.integers(1 << 31))
                body_h = rng.uniform(0.75, 0.9)
                _append_box(
                    out,
                    road,
                    z,
                    lateral,
                    (width / 2, body_h / 2, length / 2),
                    KIND_CAR,
                    paint,
                    (0.0, length, 0.3, 0.0),
                    key,
                    lift=0.25,
                )
                _append_box(
                    out,
                    road,
                    z - 0.2 * length,
                    lateral,
                    (width / 2 - 0.12, rng.uniform(0.22, 0.3), length * 0.28),
                    KIND_CAR,
                    paint,
                    (1.0, length, 0.0, 0.0),
                    key,
                    lift=0.25 + body_h,
                )
            z += rng.uniform(5.0, 9.0)
        # Poles (street lights, signs) just behind the kerb.
        z = z_min + rng.uniform(0.0, 15.0)
        while z < z_max:
            r = rng.uniform(0.06, 0.14)
            _append_box(
                out,
                road,
                z,
                side * (kerb + rng.uniform(0.3, 0.8)),
                (r, rng.uniform(2.2, 3.8), r),
                KIND_POLE,
                rng.uniform(0.3, 0.7) * np.ones(3),
                (0.0, 0.0, 0.0, 0.0),
                int(rng.integers(1 << 31)),
            )
            z += rng.uniform(12.0, 35.0)
    boxes = Boxes(
        center=np.asarray(out["center"], dtype=np.float64).reshape(-1, 3),
        rot=np.asarray(out["rot"], dtype=np.float64).reshape(-1, 3, 3),
        half=np.asarray(out["half"], dtype=np.float64).reshape(-1, 3),
        kind=np.asarray(out["kind"], dtype=np.int64),
        color=np.asarray(out["color"], dtype=np.float32).reshape(-1, 3),
        param=np.asarray(out["param"], dtype=np.float32).reshape(-1, 4),
        key=np.asarray(out["key"], dtype=np.uint32),
    )
    elevation, azimuth = rng.uniform(0.35, 1.0), rng.uniform(0, 2 * np.pi)
    sun = np.array(
        [np.cos(elevation) * np.sin(azimuth), -np.sin(elevation), np.cos(elevation) * np.cos(azimuth)]
    )
    return World(
        road=road,
        boxes=boxes,
        sun=sun,
        sky_zenith=np.array([0.25, 0.42, 0.85]) * rng.uniform(0.8, 1.1),
        sky_horizon=np.array([0.78, 0.84, 0.92]) * rng.uniform(0.85, 1.05),
        key=int(rng.integers(1 << 31)),
    )


def camera_path(rng: np.random.Generator, road: Road, n_frames: int, z_start: float) -> np.ndarray:
    """Poses ``T_world_cam0`` (n,4,4) of a car driving in the right lane at ~1 m/frame (10 Hz)."""
    i = np.arange(n_frames, dtype=np.float64)
    # Speed in m/frame: a slow drift plus a small per-frame variation (never stops, never reverses).
    speed = rng.uniform(0.75, 1.25) + 0.2 * np.sin(2 * np.pi * i / rng.uniform(40, 90) + rng.uniform(0, 6))
    speed = np.clip(speed + rng.normal(0.0, 0.03, n_frames), 0.4, 1.6)
    arc = np.concatenate([[0.0], np.cumsum(speed[:-1])])
    # Arc length -> z by integrating ds/dz = sqrt(1 + x'(z)^2) on a fine grid.
    grid = z_start + np.linspace(0.0, arc[-1] * 1.0 + 10.0, 4096)
    ds = np.sqrt(1.0 + road.slope(grid) ** 2)
    s_grid = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(grid))])
    z = np.interp(arc, s_grid, grid)
    lane = LANE_WIDTH / 2 + rng.uniform(-0.2, 0.2) + 0.15 * np.sin(2 * np.pi * i / rng.uniform(50, 120))
    yaw = np.arctan(road.slope(z)) + 0.01 * np.sin(2 * np.pi * i / rng.uniform(30, 60))
    pitch = np.deg2rad(0.6) * np.sin(2 * np.pi * i / rng.uniform(15, 40) + rng.uniform(0, 6))
    roll = np.deg2rad(0.4) * np.sin(2 * np.pi * i / rng.uniform(15, 40) + rng.uniform(0, 6))
    height = 1.65 + 0.02 * np.sin(2 * np.pi * i / rng.uniform(8, 20))
    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    for k in range(n_frames):
        heading = rot_y(yaw[k])
        poses[k, :3, :3] = heading @ rot_x(pitch[k]) @ rot_z(roll[k])
        poses[k, :3, 3] = np.array([road.x(z[k]), -height[k], z[k]]) + heading[:, 0] * lane[k]
    return poses

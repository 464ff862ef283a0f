"""Procedural static driving world and a vectorised numpy ray caster (float32).

The world frame has x right, y down, z forward (like the KITTI camera) with the ground plane at y = 0.
A drive follows a gently curving road whose centre line is ``x = road_x(z)``; along it stand building
blocks (boxes set back at varied distances, with gaps), parked cars (a body box plus a cabin box) and
thin poles. Everything that is not hit within ``GROUND_RANGE`` is sky at infinity.

Photometric consistency between views is the point of this module:

* every texture is a function of the world-anchored surface coordinates of the hit point (never of the
  pixel), so the left, right and next frames see the same surface colour;
* shading is Lambertian with a fixed sun per drive (no specular, nothing view dependent); the haze and
  the sky only depend on distance and direction, which are the same for all views up to centimetres;
* textures are band limited by the ray footprint: each noise octave fades out and each hard edge (lane
  line, mortar, window, wheel) is box filtered analytically once the pixel footprint on the surface
  approaches its size, so distant surfaces do not alias differently in each view. Supersampling
  (``ss`` x ``ss`` rays per pixel) additionally anti-aliases the geometric edges.

Pixel convention: a pinhole camera with projection ``P = K [I | t]`` renders pixel (row r, column c)
through the projected coordinate ``(u, v) = (c + 1, r + 1)``, i.e. the KITTI devkit's 1-based convention
that the evaluation recipe ``index = round(u) - 1`` assumes. A 0-based consumer uses ``cx - 1, cy - 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GROUND_RANGE = 250.0  # m; the ground ends here (hidden by haze) so the depth stays in the uint16 PNG range
HAZE_DISTANCE = 350.0  # m; e-folding distance of the aerial perspective
NEAR = 0.05  # m; boxes closer than this to the ray origin plane are culled
LANE_WIDTH = 3.4  # m; the ego car drives in the right lane, parked cars stand beyond it

KIND_SKY, KIND_GROUND, KIND_BUILDING, KIND_CAR, KIND_POLE = -1, 0, 1, 2, 3

# Corner indices of the 12 edges of a box whose corners are enumerated as bits (x, y, z) of 0..7.
_EDGES = np.array(
    [(a, a | (1 << k)) for a in range(8) for k in range(3) if not a & (1 << k)],
    dtype=np.int64,
)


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


# --------------------------------------------------------------------------------------------------
# Scene description
# --------------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------------
# Ray casting
# --------------------------------------------------------------------------------------------------


@dataclass
class Hits:
    """Nearest intersection of each ray of an (R,C) grid."""

    t: np.ndarray  # (R,C) float32 ray parameter (camera z for pinhole rays, range for unit rays); inf = sky
    obj: np.ndarray  # (R,C) int32: -1 sky, 0 ground, i + 1 box i
    face: np.ndarray  # (R,C) int8: box face 2*axis + (ray points to +axis), -1 otherwise
    local: np.ndarray  # (R,C,3) float32 hit point in the hit box's local frame


def cast(
    world: World,
    origin: np.ndarray,
    rot: np.ndarray,
    dirs: np.ndarray,
    col_u: np.ndarray,
    row_v: np.ndarray,
    col_scale: np.ndarray | None = None,
) -> Hits:
    """Intersect a grid of rays from ``origin`` with the world.

    ``dirs`` (R,C,3) float32 are ray directions in a frame rotated by ``rot`` (3x3, frame-to-world)
    whose z is positive for every ray. Ray (r, c) has x/z = ``col_u[c]`` (C,) ascending and
    y/z = ``row_v[r]·col_scale[c]`` with ``row_v`` (R,) ascending and ``col_scale`` (C,) positive
    (1 for a pinhole camera; 1/cos(azimuth) for a LiDAR sector). This lets each box be tested only
    against the block of rays inside its projected bounding box.
    """
    n_rows, n_cols = dirs.shape[:2]
    world_dirs = dirs @ rot.T.astype(np.float32)
    t = np.full((n_rows, n_cols), np.inf, dtype=np.float32)
    obj = np.full((n_rows, n_cols), KIND_SKY, dtype=np.int32)
    face = np.full((n_rows, n_cols), -1, dtype=np.int8)
    local = np.zeros((n_rows, n_cols, 3), dtype=np.float32)

    # Ground plane y = 0 below the origin (origin[1] < 0), limited to GROUND_RANGE horizontally.
    down = world_dirs[..., 1]
    with np.errstate(divide="ignore"):
        t_ground = np.where(down > 0, np.float32(-origin[1]) / down, np.inf).astype(np.float32)
    horizontal = t_ground * np.hypot(world_dirs[..., 0], world_dirs[..., 2])
    ground = horizontal < GROUND_RANGE
    t[ground] = t_ground[ground]
    obj[ground] = 0

    boxes = world.boxes
    if len(boxes.kind) == 0:
        return Hits(t, obj, face, local)
    # Cull: project the part of each box in front of the ray frame's near plane (corners plus the points
    # where edges cross the near plane); the convex hull of these contains the box's image.
    q = (boxes.corners() - origin) @ rot  # (N,8,3) in the ray frame
    qa, qb = q[:, _EDGES[:, 0]], q[:, _EDGES[:, 1]]  # (N,12,3)
    za, zb = qa[..., 2], qb[..., 2]
    crossing = (za - NEAR) * (zb - NEAR) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(crossing, (NEAR - za) / (zb - za), 0.0)
    pts = np.concatenate([q, qa + s[..., None] * (qb - qa)], axis=1)  # (N,20,3)
    valid = np.concatenate([q[..., 2] >= NEAR, crossing], axis=1)
    z = np.where(valid, pts[..., 2], 1.0)
    u, v = pts[..., 0] / z, pts[..., 1] / z
    umin, umax = np.where(valid, u, np.inf).min(1), np.where(valid, u, -np.inf).max(1)
    vmin, vmax = np.where(valid, v, np.inf).min(1), np.where(valid, v, -np.inf).max(1)
    zmin = np.where(valid, pts[..., 2], np.inf).min(1)
    c0s = np.searchsorted(col_u, umin, "left")
    c1s = np.searchsorted(col_u, umax, "right")
    if col_scale is None:
        lo, hi = vmin, vmax
    else:
        # Over the box's columns y/z = row_v·scale with scale in [s_lo, s_hi]: bound row_v either way.
        # The scale is convex along the columns (1/cos of the azimuth), so its maximum over a slice is at
        # an end; the global minimum is a valid lower bound.
        last = np.clip(c1s - 1, 0, n_cols - 1)
        s_lo = col_scale.min()
        s_hi = np.maximum(col_scale[np.minimum(c0s, n_cols - 1)], col_scale[last])
        lo = np.minimum(vmin / s_lo, vmin / s_hi)
        hi = np.maximum(vmax / s_lo, vmax / s_hi)
    r0s, r1s = np.searchsorted(row_v, lo, "left"), np.searchsorted(row_v, hi, "right")
    candidates = np.flatnonzero(valid.any(1) & (c1s > c0s) & (r1s > r0s) & (zmin < 2 * GROUND_RANGE))
    # Front to back: a box whose rays all hit something nearer than its nearest point (z <= distance
    # along any ray) is hidden and skipped, which removes most far facades behind near ones.
    candidates = candidates[np.argsort(zmin[candidates], kind="stable")]

    to_local = np.swapaxes(boxes.rot, 1, 2)  # world-to-local
    for i in candidates:
        r0, r1, c0, c1 = int(r0s[i]), int(r1s[i]), int(c0s[i]), int(c1s[i])
        blk_t = t[r0:r1, c0:c1]
        if blk_t.max() < zmin[i]:
            continue
        o = (to_local[i] @ (origin - boxes.center[i])).astype(np.float32)
        d = world_dirs[r0:r1, c0:c1] @ to_local[i].T.astype(np.float32)
        h = boxes.half[i].astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / d
            t1, t2 = (-h - o) * inv, (h - o) * inv
        t_near_axes = np.minimum(t1, t2)
        t_near = t_near_axes.max(-1)
        t_far = np.maximum(t1, t2).min(-1)
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < blk_t)
        if not hit.any():
            continue
        t_hit, d_hit = t_near[hit], d[hit]
        axis = t_near_axes[hit].argmax(-1)  # the slab entered last is the face hit
        d_axis = d_hit[np.arange(axis.size), axis]
        blk_t[hit] = t_hit
        obj[r0:r1, c0:c1][hit] = i + 1
        face[r0:r1, c0:c1][hit] = (2 * axis + (d_axis > 0)).astype(np.int8)
        local[r0:r1, c0:c1][hit] = o + t_hit[:, None] * d_hit
    return Hits(t, obj, face, local)


# --------------------------------------------------------------------------------------------------
# Band-limited procedural textures
# --------------------------------------------------------------------------------------------------


_HX, _HY = np.uint32(0x27D4EB2D), np.uint32(0x165667B1)


def _mix(h: np.ndarray) -> np.ndarray:
    """Avalanche a uint32 array (murmur-style finaliser) and map it to float32 in [0, 1)."""
    h = (h ^ (h >> np.uint32(15))) * np.uint32(0x2C1B3C6D)
    h = (h ^ (h >> np.uint32(12))) * np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _lattice(v: np.ndarray) -> np.ndarray:
    """Integer lattice coordinate (float array holding integers) as uint32, wrapping negatives."""
    return v.astype(np.int32).view(np.uint32)


def _hash(ix: np.ndarray, iy: np.ndarray, key: np.ndarray | int) -> np.ndarray:
    """Hash of integer lattice points (float arrays holding integers) to [0, 1): float32."""
    return _mix(_lattice(ix) * _HX ^ _lattice(iy) * _HY ^ np.asarray(key, dtype=np.uint32))


def _fade(footprint: np.ndarray, size: float | np.ndarray) -> np.ndarray:
    """Weight of a pattern of feature size ``size`` at this footprint: 1 when resolved, 0 once the footprint
    exceeds half its size (where it would alias)."""
    return np.clip(2.0 - 4.0 * footprint / size, 0.0, 1.0).astype(np.float32)


def noise(
    x: np.ndarray,
    y: np.ndarray,
    key: np.ndarray | int,
    wavelength: float,
    octaves: int,
    footprint: np.ndarray,
    gain: float = 0.55,
) -> np.ndarray:
    """Fractal value noise on surface coordinates (m), octaves fading with the footprint: zero mean,
    roughly within [-1, 1]; same shape as x."""
    total = np.zeros(np.shape(x), dtype=np.float32)
    keys = np.asarray(key, dtype=np.uint32)
    amp, norm = 1.0, 0.0
    for k in range(octaves):
        lam = wavelength / 2.0**k
        norm += amp
        weight = _fade(footprint, lam)
        active = np.flatnonzero(weight)
        if active.size:
            # Fine octaves only matter near the camera: evaluate them where they are resolved.
            sub = slice(None) if active.size > 0.8 * weight.size else active
            key_k = (keys if keys.ndim == 0 else keys[sub]) + np.uint32(7919 * k)
            total[sub] += np.float32(2 * amp) * weight[sub] * _value_noise(x[sub], y[sub], key_k, lam)
        amp *= gain
    return total / np.float32(norm)


def _value_noise(x: np.ndarray, y: np.ndarray, key: np.ndarray, lam: float) -> np.ndarray:
    """One octave of value noise with cell size ``lam`` (m): smooth, in [-0.5, 0.5); shape of x."""
    xs, ys = x * np.float32(1 / lam), y * np.float32(1 / lam)
    x0, y0 = np.floor(xs), np.floor(ys)
    fx, fy = xs - x0, ys - y0
    fx *= fx * (3 - 2 * fx)  # smoothstep: C1-continuous across cells
    fy *= fy * (3 - 2 * fy)
    # Hashes of the 4 cell corners; (i + 1)·H = i·H + H in uint32 arithmetic.
    hx0 = _lattice(x0) * _HX
    hx1 = hx0 + _HX
    hy = _lattice(y0) * _HY
    hy0, hy1 = hy ^ key, (hy + _HY) ^ key
    a, b, c, d = _mix(hx0 ^ hy0), _mix(hx1 ^ hy0), _mix(hx0 ^ hy1), _mix(hx1 ^ hy1)
    top = a + (b - a) * fx
    return top + (c + (d - c) * fx - top) * fy - np.float32(0.5)


def band(x: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Box-filtered indicator of lo <= x < hi over a window of width ``footprint``: in [0, 1]."""
    half = 0.5 * footprint
    return np.clip((np.minimum(x + half, hi) - np.maximum(x - half, lo)) / footprint, 0.0, 1.0)


def pulses(
    x: np.ndarray, period: float | np.ndarray, width: float | np.ndarray, footprint: np.ndarray
) -> np.ndarray:
    """Box-filtered periodic pulse train (1 on [k·period, k·period + width)): in [0, 1]."""

    def integral(s: np.ndarray) -> np.ndarray:
        k = np.floor(s / period)
        return k * width + np.minimum(s - k * period, width)

    half = 0.5 * footprint
    return np.clip((integral(x + half) - integral(x - half)) / footprint, 0.0, 1.0)


def _road_coordinates(road: Road, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lateral offset from the centre line (m, positive right) and along-road coordinate of ground
    points p (M,3): two (M,) float32 arrays."""
    x, z = p[:, 0], p[:, 2]
    lateral = (x - road.x(z)) / np.sqrt(1.0 + road.slope(z) ** 2)
    # The road is nearly straight: z stands in for the arc length.
    return lateral.astype(np.float32), z.astype(np.float32)


def _markings(road: Road, lateral: np.ndarray, along: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Coverage in [0, 1] of the white paint: dashed centre line and the solid lines between the driving
    lanes and the parking strips: (M,)."""
    return np.maximum.reduce(
        [
            band(lateral, -0.07, 0.07, fp) * pulses(along, 6.0, 3.0, fp),
            band(lateral, LANE_WIDTH, LANE_WIDTH + 0.15, fp),
            band(lateral, -LANE_WIDTH - 0.15, -LANE_WIDTH, fp),
        ]
    )


def _ground_albedo(world: World, p: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Albedo (M,3) of ground points p (M,3): asphalt with lane markings, paved sidewalk, grass beyond.

    Each material is evaluated only where its (box-filtered) coverage is non-zero.
    """
    road = world.road
    x, z = p[:, 0], p[:, 2]
    lateral, along = _road_coordinates(road, p)
    key = world.key
    off_road = np.abs(lateral) - road.half_width
    w_pave = band(off_road, 0.0, road.sidewalk, fp)
    w_grass = band(off_road, road.sidewalk, np.inf, fp)
    w_road = 1.0 - w_pave - w_grass
    albedo = np.zeros((len(fp), 3), dtype=np.float32)

    i = np.flatnonzero(w_road > 0)
    xi, zi, f = x[i], z[i], fp[i]
    shade = (
        0.24
        + 0.10 * noise(xi, zi, key, 1.0, 6, f)  # aggregate grain down to a few cm
        + 0.08 * noise(xi, zi, key + 1, 12.0, 4, f)  # repairs, wear and stains
    )
    asphalt = shade[:, None] * np.array([1.0, 1.0, 1.03], np.float32)
    marking = _markings(road, lateral[i], along[i], f)[:, None]
    albedo[i] = w_road[i, None] * (asphalt + marking * (np.float32(0.8) - asphalt))

    i = np.flatnonzero(w_pave > 0)
    xi, zi, f = x[i], z[i], fp[i]
    grout = np.maximum(pulses(lateral[i], 0.4, 0.03, f), pulses(along[i], 0.4, 0.03, f))
    paving = (0.48 + 0.12 * noise(xi, zi, key + 2, 1.0, 5, f)) * (1.0 - 0.35 * grout)
    albedo[i] += w_pave[i, None] * paving[:, None] * np.array([1.0, 0.97, 0.92], np.float32)

    i = np.flatnonzero(w_grass > 0)
    xi, zi, f = x[i], z[i], fp[i]
    grass = (0.5 + 0.6 * noise(xi, zi, key + 3, 4.0, 8, f, gain=0.7))[:, None] * np.array(
        [0.17, 0.27, 0.08], np.float32
    ) + 0.04
    albedo[i] += w_grass[i, None] * grass
    return albedo


def _box_albedo(
    world: World, idx: np.ndarray, face: np.ndarray, local: np.ndarray, fp: np.ndarray
) -> np.ndarray:
    """Albedo (M,3) of box hits: box index idx (M,), face (M,), local hit point (M,3)."""
    boxes = world.boxes
    kind, color, param, key = boxes.kind[idx], boxes.color[idx], boxes.param[idx], boxes.key[idx]
    axis = face // 2
    # Surface coordinates of the face: (along, up) for lateral faces, (across, up) for end faces and
    # (along, across) for the top.
    lx, ly, lz = local[:, 0], local[:, 1], local[:, 2]
    s = np.where(axis == 0, lz, lx) + 100.0 * face  # distinct textures on each face
    t = np.where(axis == 1, lz, boxes.half[idx, 1] - ly)  # height above the box base (y points down)
    albedo = np.empty((len(idx), 3), dtype=np.float32)

    sel = kind == KIND_BUILDING
    if sel.any():
        ss, tt, f, k = s[sel], t[sel], fp[sel], key[sel]
        wall = 1.0 + 0.3 * noise(ss, tt, k + 5, 8.0, 3, f)  # weathering, stains
        brick = np.flatnonzero(param[sel, 0] < 0.5)
        plaster = np.flatnonzero(param[sel, 0] >= 0.5)
        # Bricks (0.25 x 0.08 m, rows offset by half a brick) with mortar; plaster = fractal noise.
        bs, bt, bf = ss[brick], tt[brick], f[brick]
        row = np.floor(bt / 0.08)
        shifted = bs + 0.125 * (row % 2)
        mortar = np.maximum(pulses(bt, 0.08, 0.012, bf), pulses(shifted, 0.25, 0.012, bf))
        per_brick = (_hash(np.floor(shifted / 0.25), row, k[brick]) - 0.5) * _fade(bf, 0.08)
        wall[brick] *= 1.0 + 0.4 * per_brick - 0.35 * mortar + 0.1 * noise(bs, bt, k[brick], 0.6, 3, bf)
        wall[plaster] *= 1.0 + 0.35 * noise(ss[plaster], tt[plaster], k[plaster], 1.0, 6, f[plaster])
        # Windows on a per-building grid; the ground floor starts 0.9 m up; a darker cornice per floor.
        dx, dy, frac = param[sel, 1], param[sel, 2], param[sel, 3]
        wall *= 1.0 - 0.3 * pulses(tt - 0.9 + 0.15, dy, 0.25, f)
        cell_x, cell_y = np.floor(ss / dx), np.floor((tt - 0.9) / dy)
        window = pulses(ss - 0.5 * dx * (1 - frac), dx, frac * dx, f) * pulses(
            tt - 0.9 - 0.2 * dy, dy, 0.55 * dy, f
        )
        window = window * (tt > 0.9) * (tt < boxes.half[idx[sel], 1] * 2 - 0.6)
        glass = 0.08 + 0.25 * _hash(cell_x, cell_y, k + 11) * _fade(f, 0.5 * dx)
        frame = (
            0.85 * window
            - 0.85
            * pulses(ss - 0.5 * dx * (1 - frac) + 0.06, dx, frac * dx - 0.12, f)
            * pulses(tt - 0.9 - 0.2 * dy + 0.06, dy, 0.55 * dy - 0.12, f)
            * window
        )
        wall_rgb = color[sel] * wall[:, None]
        glass_rgb = glass[:, None] * np.array([0.8, 0.9, 1.0], np.float32)
        w_glass = (window - frame)[:, None]
        w_frame = frame[:, None]
        albedo[sel] = (1 - w_glass - w_frame) * wall_rgb + w_glass * glass_rgb + w_frame * 0.75
    sel = kind == KIND_CAR
    if sel.any():
        ss, tt, f, k = s[sel], t[sel], fp[sel], key[sel]
        cabin = param[sel, 0] > 0.5
        dirt = 1.0 + 0.3 * noise(ss, tt, k, 1.0, 6, f)
        # Panel seams and a mid-height trim line give the paint structure at every distance.
        seams = np.maximum(pulses(ss, 1.1, 0.03, f), band(tt, 0.55, 0.6, f) * ~cabin)
        paint = color[sel] * (dirt * (1.0 - 0.5 * seams))[:, None]
        # Cabin sides are glass with a painted frame; the body has a dark sill strip and a plate line.
        glass = band(tt, 0.05, 2.0, f) * cabin * (face[sel] // 2 != 1)
        sill = band(tt, 0.0, 0.18, f) * ~cabin
        dark = np.maximum(glass, sill)[:, None]
        albedo[sel] = (1 - dark) * paint + dark * np.array([0.06, 0.07, 0.08], np.float32) * dirt[:, None]
    sel = kind == KIND_POLE
    if sel.any():
        ss, tt, f, k = s[sel], t[sel], fp[sel], key[sel]
        stripes = 1.0 - 0.4 * pulses(tt, 0.6, 0.1, f) + 0.1 * noise(ss, tt, k, 0.3, 4, f)
        albedo[sel] = color[sel] * stripes[:, None]
    return albedo


def _sky(world: World, dirs: np.ndarray) -> np.ndarray:
    """Sky radiance (M,3) for world directions (M,3): a zenith-horizon gradient with soft clouds; it only
    depends on the direction, as it should at infinity."""
    unit = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    up = np.clip(-unit[:, 1], 0.0, 1.0)
    mix = (1 - up) ** 3
    base = world.sky_zenith * (1 - mix[:, None]) + world.sky_horizon * mix[:, None]
    # Clouds on a virtual plane: coordinates grow towards the horizon and fade there.
    h = np.maximum(up, 0.05)
    cloud = noise(unit[:, 0] / h, unit[:, 2] / h, world.key + 9, 1.5, 4, np.full(len(up), 1e-3, np.float32))
    cloud = np.clip(cloud * 1.5 + 0.1, 0.0, 1.0) * np.clip(up * 4, 0.0, 1.0)
    return (base + cloud[:, None] * (0.95 - base)).astype(np.float32)


def shade(
    world: World, hits: Hits, origin: np.ndarray, world_dirs: np.ndarray, pixel_angle: float
) -> np.ndarray:
    """Linear radiance (R,C,3) of cast rays.

    ``world_dirs`` (R,C,3) are the rays' world directions (scaled so that ``t`` multiplies them) and
    ``pixel_angle`` the angular size of one ray (rad), used for the footprint that band-limits textures.
    """
    shape = hits.t.shape
    t = hits.t.reshape(-1)
    obj = hits.obj.reshape(-1)
    dirs = world_dirs.reshape(-1, 3)
    radiance = np.empty((t.size, 3), dtype=np.float32)
    sky = obj == KIND_SKY
    radiance[sky] = _sky(world, dirs[sky])

    surf = ~sky
    dist = t[surf] * np.linalg.norm(dirs[surf], axis=-1)
    unit = dirs[surf] / np.linalg.norm(dirs[surf], axis=-1, keepdims=True)
    normal = np.zeros((dist.size, 3), dtype=np.float32)
    albedo = np.empty((dist.size, 3), dtype=np.float32)
    o_surf = obj[surf]
    is_ground = o_surf == 0
    normal[is_ground] = (0.0, -1.0, 0.0)
    box_idx = o_surf[~is_ground] - 1
    face = hits.face.reshape(-1)[surf][~is_ground].astype(np.int64)
    axis, positive = face // 2, face % 2
    # The visible face's outward normal points against the ray along its axis.
    local_n = np.zeros((box_idx.size, 3), dtype=np.float64)
    local_n[np.arange(box_idx.size), axis] = np.where(positive == 1, -1.0, 1.0)
    normal[~is_ground] = np.einsum("nij,nj->ni", world.boxes.rot[box_idx], local_n)
    cos_in = np.maximum(np.abs(np.sum(unit * normal, axis=-1)), 0.02)
    # Footprint: the geometric mean of the footprint's minor (dist·angle) and major (…/cos) axes.
    fp = (dist * pixel_angle / np.sqrt(cos_in)).astype(np.float32)

    p = origin + dist[:, None] * unit
    albedo[is_ground] = _ground_albedo(world, p[is_ground], fp[is_ground])
    albedo[~is_ground] = _box_albedo(
        world, box_idx, face, hits.local.reshape(-1, 3)[surf][~is_ground], fp[~is_ground]
    )
    light = 0.45 + 0.75 * np.maximum(normal @ world.sun.astype(np.float32), 0.0)
    lit = albedo * light[:, None]
    haze = np.exp(-dist / HAZE_DISTANCE).astype(np.float32)[:, None]
    radiance[surf] = haze * lit + (1 - haze) * world.sky_horizon.astype(np.float32)
    return radiance.reshape(*shape, 3)


def lidar_reflectance(world: World, obj: np.ndarray, points: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Reflectance in [0, 1] of LiDAR returns: (M,) for hit objects obj (M,) at world points (M,3) and
    ranges (M,). Material based (no texture detail): asphalt is dark, lane paint bright, box surfaces
    follow the luminance of their base colour."""
    reflect = np.empty(obj.shape, dtype=np.float32)
    ground = obj == 0
    lateral, along = _road_coordinates(world.road, points[ground])
    # A beam footprint of ~3 mrad blurs the paint edges.
    marking = _markings(world.road, lateral, along, (3e-3 * distance[ground]).astype(np.float32))
    reflect[ground] = 0.08 + 0.75 * marking
    color = world.boxes.color[obj[~ground] - 1]
    reflect[~ground] = 0.15 + 0.6 * (color @ np.array([0.3, 0.59, 0.11], np.float32))
    return np.clip(reflect, 0.0, 1.0)


# --------------------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------------------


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

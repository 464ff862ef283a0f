"""Shading of cast rays: band-limited procedural textures, the materials of the ground, boxes and sky,
Lambertian light and haze, and the LiDAR reflectance of a return.

Photometric consistency between views is the point of this module:

* every texture is a function of the world-anchored surface coordinates of the hit point (never of the
  pixel), so the left, right and next frames see the same surface colour;
* shading is Lambertian with a fixed sun per drive (no specular, nothing view dependent); the haze and
  the sky only depend on distance and direction, which are the same for all views up to centimetres;
* textures are band limited by the ray footprint: each noise octave fades out and each hard edge (lane
  line, mortar, window, wheel) is box filtered analytically once the pixel footprint on the surface
  approaches its size, so distant surfaces do not alias differently in each view. Supersampling
  (``ss`` x ``ss`` rays per pixel, :func:`undemon.synth.renderer.render_pinhole`) additionally
  anti-aliases the geometric edges.
"""

from __future__ import annotations

import numpy as np

from undemon.synth.raycast import Hits
from undemon.synth.scene import KIND_BUILDING, KIND_CAR, KIND_POLE, KIND_SKY, LANE_WIDTH, Road, World

HAZE_DISTANCE = 350.0  # m; e-folding distance of the aerial perspective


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


# --------------------------------------------------------------------------------------------------
# Materials and light
# --------------------------------------------------------------------------------------------------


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

"""Vectorised numpy ray casting (float32) against a synthetic scene: the nearest ground or box hit of
every ray of a grid, with each box tested only against the block of rays inside its projected bounds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from undemon.synth.scene import GROUND_RANGE, KIND_SKY, World

NEAR = 0.05  # m; boxes closer than this to the ray origin plane are culled

# Corner indices of the 12 edges of a box whose corners are enumerated as bits (x, y, z) of 0..7.
_EDGES = np.array(
    [(a, a | (1 << k)) for a in range(8) for k in range(3) if not a & (1 << k)],
    dtype=np.int64,
)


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

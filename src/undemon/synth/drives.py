"""Which scene and camera path each drive, odometry sequence and stereo scene gets.

Everything is deterministic for a seed: each drive, scene and frame draws from its own
``numpy.random.Generator`` seeded with ``(seed, world id, frame)``, so a process pool renders the same
bytes as a single process. The world ids of the small world are a stream offset plus the drive's index;
those of the KITTI-shaped world a hash of the drive's name, so a drive renders the same whatever else
the world holds. The ``*_world`` functions rebuild what is behind a generated sequence, to re-render it.
"""

from __future__ import annotations

import zlib

import numpy as np

from undemon.synth.scene import World, build_world, camera_path

# Stream ids that keep the random draws of different worlds independent.
RAW_STREAM, ODOMETRY_STREAM, STEREO_STREAM = 1000, 2000, 3000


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
    offsets = {"raw": RAW_STREAM, "odometry": ODOMETRY_STREAM, "stereo": STEREO_STREAM}
    if kind not in offsets:
        raise ValueError(f"kind must be one of {', '.join(offsets)}, got {kind!r}")
    return make_drive(seed, offsets[kind] + index, n_frames)


def kitti_world_id(kind: str, folder: str) -> int:
    """A stable stream id per drive, so a drive renders the same whatever else the world holds."""
    return 4000 + zlib.crc32(f"{kind}:{folder}".encode()) % 1_000_000


def kitti_drive_world(seed: int, kind: str, folder: str, length: int) -> tuple[World, np.ndarray]:
    """World and camera-0 poses ``T_world_cam0`` (length,4,4) behind a KITTI-shaped drive (``kind`` raw
    or odometry; ``length`` = the manifest's ``drive_lengths`` entry), to re-render a frame."""
    return make_drive(seed, kitti_world_id(kind, folder), length)

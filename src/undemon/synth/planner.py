"""What the synthetic worlds hold: the presets of the small world and the KITTI-shaped world's spec, and
the plans derived from them (drives, frames, split lines, render jobs), before anything is rendered.

Presets of the small world (native size H x W, supersampling ss x ss, LiDAR azimuth step / field of
view):

=============  ===========  ==  ===================================  ========  ========  ===========
preset         H x W        ss  raw drives (frames)                  stereo    odometry  LiDAR
=============  ===========  ==  ===================================  ========  ========  ===========
tiny           128 x 416    1   2 train/val (5, 5), 1 test (4)       3 pairs   09: 5     0.4° / 180°
default        128 x 416    1   4 train/val (4 x 75), 1 test (35)    20 pairs  00: 36    0.2° / 180°
                                                                               09: 40
bench_eigen    128 x 416    1   2 train/val (8, 8), 7 test (697)     4 pairs   09: 6     0.2° / 180°
tiny_hd        256 x 832    1   1 train/val (3), 1 test (6)          3 pairs   09: 5     0.2° / 180°
=============  ===========  ==  ===================================  ========  ========  ===========

128 x 416 is KITTI's 375 x 1242 divided by ~3. ``tiny`` is for unit tests; ``default`` feeds the
default training run (several hundred training frames, a disjoint test drive, rendered by 2
processes); ``bench_eigen`` has an Eigen-sized test split of exactly 697 frames over 7 drives for the
evaluation benchmarks; ``tiny_hd`` is a small world at twice the native size for checks against the
sparse LiDAR ground truth: a LiDAR point lies up to half a pixel off the pixel centre it is rounded to,
so the GT's rounding error halves at twice the size. Train/val frames: every interior frame of a train
drive, every ``val_every``-th one to val. Test drives are disjoint from the train/val drives; train/val
frames have both temporal neighbours in their drive.

The KITTI-shaped world (:class:`KittiWorldSpec`) covers given split lists instead: their date and drive
names, the frames they name and the neighbours that exist in the real drive, odometry sequences at their
real lengths, KITTI 2015 images with their multi-view neighbours, and a filtered copy of each list.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from undemon.kitti.layout import STEREO_KEY_FRAME
from undemon.kitti.splits import (
    PKG_PREFIX,
    SplitEntry,
    format_split_line,
    parse_split_file,
    resolve_split_path,
    shipped_split,
    shipped_splits,
)
from undemon.synth.drives import ODOMETRY_STREAM, RAW_STREAM, STEREO_STREAM
from undemon.synth.rig import ODOMETRY_SEQUENCES

#: The sub-folder of the world that each data mode reads.
SUBTREES: dict[str, str] = {"raw": "raw", "kitti_stereo": "kitti_stereo", "odometry": "odometry"}
#: The raw dates the small world's drives cycle through.
DATES = ("2011_09_26", "2011_09_28", "2011_09_29", "2011_09_30", "2011_10_03")
#: KITTI 2015 multi-view sequences run from frame 00 to 20 around the annotated frame 10.
STEREO_MULTIVIEW = (0, 20)


# --------------------------------------------------------------------------------------------------
# The small world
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
    "default": Preset(128, 416, 1, (75, 75, 75, 75), (35,), 10, 20, ((0, 36), (9, 40)), 0.2, 180.0, 2),
    "bench_eigen": Preset(128, 416, 1, (8, 8), (100,) * 6 + (97,), 3, 4, ((9, 6),), 0.2, 180.0, 2),
    "tiny_hd": Preset(256, 832, 1, (3,), (6,), 3, 3, ((9, 5),), 0.2, 180.0, 1),
}


@dataclass(frozen=True)
class Drive:
    """One raw drive of the small world: its date, drive number, length and random stream."""

    date: str
    number: int
    n_frames: int
    world_id: int

    @property
    def folder(self) -> str:
        """``<date>/<date>_drive_<number>_sync``, as in KITTI raw."""
        return f"{self.date}/{self.date}_drive_{self.number:04d}_sync"


def plan_drives(preset: Preset) -> tuple[list[Drive], list[Drive]]:
    """Train/val drives and test drives: dates cycle through KITTI's, numbers are unique."""
    drives = [
        Drive(DATES[k % len(DATES)], k + 1, n, RAW_STREAM + k)
        for k, n in enumerate(preset.train_drives + preset.test_drives)
    ]
    return drives[: len(preset.train_drives)], drives[len(preset.train_drives) :]


def raw_split_lines(preset: Preset, train: list[Drive], test: list[Drive]) -> dict[str, list[str]]:
    """monodepth2 split lines; train/val skip each drive's first and last frame (no t-1 / t+1)."""
    lines: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for drive in train:
        for i in range(1, drive.n_frames - 1):
            split = "val" if i % preset.val_every == 0 else "train"
            lines[split].append(f"{drive.folder} {i} l")
    for drive in test:
        lines["test"] += [f"{drive.folder} {i:010d} l" for i in range(drive.n_frames)]
    return lines


@dataclass(frozen=True)
class Job:
    """Frames [start, stop) of one drive / sequence / stereo scene; picklable for the process pool."""

    kind: str  # "raw" | "odometry" | "stereo"
    world_id: int
    n_frames: int
    start: int
    stop: int
    root: str  # the tree: <world>/raw, <world>/odometry or <world>/kitti_stereo
    folder: str  # drive folder, two-digit sequence or "training"
    name: int = 0  # stereo pair index


def plan_jobs(preset: Preset, tmp: Path, train: list[Drive], test: list[Drive], chunk: int) -> list[Job]:
    """The render jobs of a world written under ``tmp``: ``chunk`` frames of a drive or sequence each,
    one per stereo pair."""
    raw, odometry, stereo = (str(tmp / SUBTREES[mode]) for mode in ("raw", "odometry", "kitti_stereo"))
    jobs = []
    for drive in train + test:
        jobs += [
            Job("raw", drive.world_id, drive.n_frames, s, min(s + chunk, drive.n_frames), raw, drive.folder)
            for s in range(0, drive.n_frames, chunk)
        ]
    for seq, n in preset.odometry:
        jobs += [
            Job("odometry", ODOMETRY_STREAM + seq, n, s, min(s + chunk, n), odometry, f"{seq:02d}")
            for s in range(0, n, chunk)
        ]
    jobs += [
        Job("stereo", STEREO_STREAM + k, 1, 0, 1, stereo, "training", k) for k in range(preset.stereo_pairs)
    ]
    return jobs


# --------------------------------------------------------------------------------------------------
# The KITTI-shaped world: the real drive names, frame numbers, image sizes and calibrations
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KittiWorldSpec:
    """What :func:`generate_kitti` writes.

    Attributes:
        splits: split lists (``pkg://<name>`` for a shipped one, or a path) in any of the KITTI formats;
            raw lines go to ``raw/``, odometry lines to ``odometry/``, KITTI 2015 lines to
            ``kitti_stereo/``.
        drives: keep the first ``drives`` drives (sequences) of each list in order of appearance
            (``None``: all).
        frames_per_drive: keep this many frames of each kept drive: evenly spaced over the frames the
            list names, the first and last included (odometry: the first ones, consecutive, since the
            pose evaluation slides over consecutive frames; KITTI 2015: the first images). ``None``: all.
        neighbours: also render the ``t-1``/``t+1`` of every kept frame that exist in the real drive
            (the drive's range is frame 0 to the largest frame any shipped list or ``splits`` names;
            odometry: the sequence's real length; KITTI 2015: frames 00-20).
        image_ext: ``png`` (as downloaded) or ``jpg`` (the common conversion, quality 92).
        render_scale: render at this fraction of the native size and resize to it (native-size files
            either way; < 1 trades image detail for speed; the geometry and LiDAR are unaffected).
        seed: world seed.
    """

    splits: tuple[str, ...]
    drives: int | None = None
    frames_per_drive: int | None = None
    neighbours: bool = True
    image_ext: str = "png"
    render_scale: float = 1.0
    seed: int = 0

    def validate(self) -> None:
        if not self.splits:
            raise ValueError("give at least one split list")
        if self.image_ext not in ("png", "jpg"):
            raise ValueError(f"image_ext must be 'png' or 'jpg', got {self.image_ext!r}")
        if not 0.0 < self.render_scale <= 1.0:
            raise ValueError(f"render_scale must lie in (0, 1], got {self.render_scale}")
        for name in ("drives", "frames_per_drive"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1 or None, got {value}")


def _list_name(value: str) -> str:
    """Where a split's filtered copy goes under ``<tree>/splits/``: the shipped name, or the file name."""
    return value[len(PKG_PREFIX) :] if value.startswith(PKG_PREFIX) else Path(value).name


def _evenly(values: list[int], count: int | None) -> list[int]:
    """``count`` values of the sorted ``values``, evenly spaced, first and last included."""
    if count is None or count >= len(values):
        return values
    if count == 1:
        return values[:1]
    picks = np.unique(np.round(np.linspace(0, len(values) - 1, count)).astype(np.int64))
    return [values[i] for i in picks]


@dataclass
class KittiPlan:
    """Per tree (raw / odometry / kitti_stereo): frames to render per folder, scans, filtered lists."""

    frames: dict[tuple[str, str], set[int]] = field(default_factory=dict)
    scans: dict[tuple[str, str], set[int]] = field(default_factory=dict)
    lengths: dict[tuple[str, str], int] = field(default_factory=dict)
    lists: dict[str, tuple[str, list[str], int]] = field(default_factory=dict)  # name -> kind, lines, total


def _drive_lengths(entries: dict[str, list[SplitEntry]]) -> dict[tuple[str, str], int]:
    """Frames per drive as the shipped lists (and the given ones) know it: the largest frame named + 1."""
    last: dict[tuple[str, str], int] = {}
    sources = [parse_split_file(shipped_split(name)) for name in shipped_splits()]
    for group in [*sources, *entries.values()]:
        for entry in group:
            key = (entry.kind, entry.folder)
            last[key] = max(last.get(key, 0), entry.frame)
    return {key: frame + 1 for key, frame in last.items()}


def plan_kitti(spec: KittiWorldSpec) -> KittiPlan:
    """Which frames to render, which lines each filtered list keeps (no rendering, no writing)."""
    parsed: dict[str, list[SplitEntry]] = {}
    for value in spec.splits:
        name = _list_name(value)
        if name in parsed:
            raise ValueError(f"two split lists would both be written as splits/{name}")
        parsed[name] = parse_split_file(resolve_split_path(value, "."))
    lengths = _drive_lengths(parsed)
    plan = KittiPlan()
    for name, entries in parsed.items():
        kinds = {e.kind for e in entries}
        if len(kinds) != 1:
            raise ValueError(f"{name} mixes entry kinds {sorted(kinds)}")
        kind = entries[0].kind
        by_folder: dict[str, list[int]] = {}
        for entry in entries:
            by_folder.setdefault(entry.folder, []).append(entry.frame)
        kept: set[tuple[str, int]] = set()
        for folder in list(by_folder)[: spec.drives]:
            frames = sorted(set(by_folder[folder]))
            if kind == "raw":
                chosen = _evenly(frames, spec.frames_per_drive)
            else:
                chosen = frames[: spec.frames_per_drive]
            kept.update((folder, f) for f in chosen)
        lines = [e for e in entries if (e.folder, e.frame) in kept]
        fmt = "monodepth" if kind == "kitti_stereo" else ("odometry" if kind == "odometry" else "monodepth2")
        plan.lists[name] = (kind, [format_split_line(e, fmt) for e in lines], len(entries))
        for entry in lines:
            key = (kind, entry.folder)
            if kind == "kitti_stereo":
                key = (kind, f"{entry.folder}:{entry.frame}")
                first, last = STEREO_MULTIVIEW
                wanted = {STEREO_KEY_FRAME + o for o in ((-1, 0, 1) if spec.neighbours else (0, 1))}
                plan.frames.setdefault(key, set()).update(f for f in wanted if first <= f <= last)
                plan.lengths[key] = entry.frame
                continue
            if kind == "odometry":
                length = ODOMETRY_SEQUENCES.get(int(entry.folder), ("", lengths[key]))[1]
                length = max(length, lengths[key] + 1)  # the pair lists also read i + 1
            else:
                length = lengths[key]
            plan.lengths[key] = length
            # Odometry lines are pairs (i, i+1): i+1 is always read; raw needs t+1 only with neighbours.
            offsets = (-1, 0, 1) if spec.neighbours else ((0, 1) if kind == "odometry" else (0,))
            plan.frames.setdefault(key, set()).update(
                entry.frame + o for o in offsets if 0 <= entry.frame + o < length
            )
            if kind == "raw":
                plan.scans.setdefault(key, set()).add(entry.frame)
    return plan


@dataclass(frozen=True)
class KittiJob:
    """Frames of one raw drive / odometry sequence / KITTI 2015 image to render (picklable)."""

    kind: str  # "raw" | "odometry" | "kitti_stereo"
    folder: str  # raw drive folder, two-digit sequence, or "training"
    length: int  # frames in the drive (the camera path), or the stereo index
    frames: tuple[int, ...]  # frames to render (raw/odometry) or multi-view frames (stereo)
    scans: tuple[int, ...]  # frames that also get a Velodyne scan
    root: str
    seed: int
    image_ext: str
    render_scale: float


def kitti_jobs(plan: KittiPlan, tmp: Path, spec: KittiWorldSpec, chunk: int) -> list[KittiJob]:
    jobs = []
    for (kind, folder), frames in sorted(plan.frames.items()):
        root = str(tmp / SUBTREES[kind])
        ordered = sorted(frames)
        scans = tuple(sorted(plan.scans.get((kind, folder), ())))
        name = folder.split(":")[0] if kind == "kitti_stereo" else folder
        for start in range(0, len(ordered), chunk):
            jobs.append(
                KittiJob(
                    kind,
                    name,
                    plan.lengths[(kind, folder)],
                    tuple(ordered[start : start + chunk]),
                    scans,
                    root,
                    spec.seed,
                    spec.image_ext,
                    spec.render_scale,
                )
            )
    return jobs

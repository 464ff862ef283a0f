"""Writing the synthetic worlds in the real KITTI layouts and file formats: :func:`generate` (the small
world of a preset) and :func:`generate_kitti` (the KITTI-shaped world of given split lists).

``generate(root, preset, seed)`` renders static driving scenes (:mod:`undemon.synth.scene`) with the
rig of :mod:`undemon.synth.rig` and writes, under ``root`` (layout in docs/design.md):

* ``raw/``: KITTI raw drives (``image_02``/``image_03`` 8-bit RGB PNG, ``velodyne_points`` float32 bin,
  ``proj_depth/groundtruth/image_02|image_03`` uint16 depth PNG = camera z·256), per-date
  ``calib_cam_to_cam.txt`` / ``calib_velo_to_cam.txt``, and ``splits/{train,val,test}_files.txt`` in the
  monodepth2 format.
* ``kitti_stereo/training/``: KITTI 2015 stereo pairs ``image_2|image_3/NNNNNN_10.png``, ``disp_occ_0``
  (every surface pixel) and ``disp_noc_0`` (pixels also visible in the right view) as uint16 PNG =
  disparity·256 (0 = invalid), ``calib_cam_to_cam/NNNNNN.txt``, plus ``kitti_stereo/test_files.txt``
  in the monodepth format. Each pair comes from its own scene, unrelated to the raw drives.
* ``odometry/``: ``sequences/XX/image_2|image_3/%06d.png``, ``calib.txt``, ``times.txt``,
  ``poses/XX.txt`` (pose of camera 0 at frame i in the camera-0 frame of frame 0, 3x4 row-major),
  ``test_files_XX.txt`` (``<seq> <frame> l``, one line per pair ``(i, i+1)``: frames 0 … n-2, as
  monodepth2's lists) for the test sequences 09/10 and ``train_files.txt`` / ``val_files.txt`` for the
  others.
* ``manifest.json``, written last: format version, preset, seed, sizes, counts, rig, timing.

``generate_kitti(root, spec)`` writes the same kind of scenes in the real layout of the spec's split
lists (:class:`~undemon.synth.planner.KittiWorldSpec`): each date's native size (1242x375 2011_09_26,
1224x370 09_28, 1238x374 09_29, 1226x370 09_30, 1241x376 10_03) with its calibration, a
full-revolution Velodyne scan per listed frame, PNG or JPEG, odometry sequences at their real lengths
and sizes, KITTI 2015 images with their multi-view neighbours, and a filtered copy of each list
(docs/kitti.md).

Both are idempotent and atomic: everything is written into a temporary folder beside ``root`` that is
renamed into place once complete, so ``root`` never holds a partial tree.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import secrets
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from undemon.errors import DataError
from undemon.kitti.calib import write_calib_file
from undemon.kitti.files import (
    format_numbers,
    write_poses,
    write_rgb_jpeg,
    write_rgb_png,
    write_text,
    write_times,
    write_uint16_png,
    write_velodyne,
)
from undemon.kitti.layout import STEREO_KEY_FRAME, OdometryLayout, RawLayout, StereoLayout, drive_date
from undemon.kitti.splits import write_split_file
from undemon.machine import MachineUsage
from undemon.synth.drives import ODOMETRY_STREAM, kitti_world_id, make_drive
from undemon.synth.planner import (
    PRESETS,
    STEREO_MULTIVIEW,
    SUBTREES,
    Drive,
    Job,
    KittiJob,
    KittiPlan,
    KittiWorldSpec,
    Preset,
    kitti_jobs,
    plan_drives,
    plan_jobs,
    plan_kitti,
    raw_split_lines,
)
from undemon.synth.renderer import render_native, render_stereo, scan_rig_lidar, stereo_disparities
from undemon.synth.rig import (
    CAMERA_HEIGHT,
    KITTI_LIDAR_FOV,
    KITTI_LIDAR_STEP,
    ODOMETRY_SEQUENCES,
    Rig,
    cam_to_cam_entries,
    kitti_rig,
    make_rig,
    odometry_rig,
    stereo_date,
    velo_to_cam_entries,
)

#: Version of the small world's layout: :func:`generate` refuses a world written with another one.
FORMAT_VERSION = 2
#: Format of the KITTI-shaped world's manifest (``kind: kitti``).
KITTI_FORMAT_VERSION = 1
FRAME_RATE = 10.0  # Hz, the odometry timestamps' nominal rate
#: The JPEG quality of the usual KITTI conversion (monodepth2's README: ImageMagick ``-quality 92``).
KITTI_JPEG_QUALITY = 92


# --------------------------------------------------------------------------------------------------
# The small world
# --------------------------------------------------------------------------------------------------


def _depth_or_none(depth: np.ndarray) -> np.ndarray:
    """Depth map with 0 for the sky (the PNG convention for 'no ground truth')."""
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


def _run_job(job: Job, seed: int, preset_name: str) -> None:
    """Render and write the frames of one job (runs in a worker process or inline)."""
    preset = PRESETS[preset_name]
    rig = make_rig(preset.height, preset.width)
    world, poses = make_drive(seed, job.world_id, job.n_frames)
    root = Path(job.root)
    for i in range(job.start, job.stop):
        rng = np.random.default_rng([seed, job.world_id, i, 2])
        frame = render_stereo(world, poses[i], rig, preset.supersample, rng)
        if job.kind == "raw":
            raw = RawLayout(root)
            for cam, image, depth in ((2, frame.left, frame.depth_left), (3, frame.right, frame.depth_right)):
                write_rgb_png(_png(raw.image_stem(job.folder, cam, i)), image, durable=False)
                write_uint16_png(raw.dense_depth(job.folder, cam, i), _depth_or_none(depth), durable=False)
            scan = scan_rig_lidar(world, poses[i], rig, preset.lidar_step, preset.lidar_fov)
            write_velodyne(raw.velodyne(job.folder, i), scan, durable=False)
        elif job.kind == "odometry":
            odometry = OdometryLayout(root)
            write_rgb_png(_png(odometry.image_stem(job.folder, 2, i)), frame.left, durable=False)
            write_rgb_png(_png(odometry.image_stem(job.folder, 3, i)), frame.right, durable=False)
        else:
            stereo = StereoLayout(root)
            write_rgb_png(_png(stereo.image_stem(job.folder, 2, job.name)), frame.left, durable=False)
            write_rgb_png(_png(stereo.image_stem(job.folder, 3, job.name)), frame.right, durable=False)
            occ, noc = stereo_disparities(frame.depth_left, frame.depth_right, rig.fx, rig.baseline)
            write_uint16_png(stereo.disparity(job.folder, job.name, occluded=True), occ, durable=False)
            write_uint16_png(stereo.disparity(job.folder, job.name), noc, durable=False)


def _png(stem: Path) -> Path:
    """The PNG file of an image stem."""
    return stem.with_name(f"{stem.name}.png")


def _run_job_star(args: tuple[Job, int, str]) -> None:
    """:func:`_run_job` of one argument tuple (``Pool.imap_unordered`` passes one)."""
    _run_job(*args)


def _write_metadata(
    preset: Preset, seed: int, tmp: Path, rig: Rig, train: list[Drive], test: list[Drive]
) -> dict[str, int]:
    """Calibration, split files, odometry poses/times; returns the split sizes."""
    cam_entries, velo_entries = cam_to_cam_entries(rig), velo_to_cam_entries(rig)
    raw = RawLayout(tmp / SUBTREES["raw"])
    for date in sorted({d.date for d in train + test}):
        write_calib_file(raw.cam_to_cam(date), cam_entries, durable=False)
        write_calib_file(raw.velo_to_cam(date), velo_entries, durable=False)
    lines = raw_split_lines(preset, train, test)
    for split, split_lines in lines.items():
        write_split_file(raw.root / "splits" / f"{split}_files.txt", split_lines, durable=False)

    stereo = StereoLayout(tmp / SUBTREES["kitti_stereo"])
    for k in range(preset.stereo_pairs):
        write_calib_file(stereo.calib("training", k), cam_entries, durable=False)
    write_split_file(
        stereo.root / "test_files.txt",
        [
            f"training/image_2/{k:06d}_10.png training/image_3/{k:06d}_10.png"
            for k in range(preset.stereo_pairs)
        ],
        durable=False,
    )

    odometry = OdometryLayout(tmp / SUBTREES["odometry"])
    calib = [(f"P{c}", format_numbers(rig.P_rect(c).reshape(-1), ".12e")) for c in range(4)]
    calib.append(("Tr", format_numbers(rig.velo_to_cam[:3].reshape(-1), ".12e")))
    odo_lines: dict[str, list[str]] = {"train": [], "val": []}
    for seq, n in preset.odometry:
        sequence = f"{seq:02d}"
        write_calib_file(odometry.calib(sequence), calib, durable=False)
        rng = np.random.default_rng([seed, ODOMETRY_STREAM + seq, 3])
        # KITTI's timestamps are not exactly 0.1 s apart: a few ms of jitter.
        times = np.concatenate([[0.0], np.cumsum(1.0 / FRAME_RATE + rng.uniform(-0.003, 0.003, n - 1))])
        write_times(odometry.times(sequence), times, durable=False)
        _, poses = make_drive(seed, ODOMETRY_STREAM + seq, n)
        write_poses(odometry.poses(sequence), np.linalg.inv(poses[0]) @ poses, durable=False)
        if seq in (9, 10):
            # monodepth2's lists name the pairs (i, i+1): n-1 lines (1590 for the 1591 frames of seq 09).
            write_split_file(
                odometry.root / f"test_files_{sequence}.txt",
                [f"{seq} {i} l" for i in range(n - 1)],
                durable=False,
            )
        else:
            for i in range(1, n - 1):
                odo_lines["val" if i % preset.val_every == 0 else "train"].append(f"{seq} {i} l")
    if any(odo_lines.values()):
        for split, split_lines in odo_lines.items():
            write_split_file(odometry.root / f"{split}_files.txt", split_lines, durable=False)
    sizes = {f"raw_{k}": len(v) for k, v in lines.items()}
    sizes.update({f"odometry_{k}": len(v) for k, v in odo_lines.items()})
    return sizes


def _tree_size(root: Path) -> dict[str, dict[str, int]]:
    """Number of files and bytes per top-level folder (raw, kitti_stereo, odometry)."""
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
    # mkdir, not mkdtemp: the folder becomes root, so it gets the umask's permissions (mkdtemp: 0700).
    tmp = root.parent / f".{root.name}.partial-{secrets.token_hex(6)}"
    tmp.mkdir()
    try:
        train, test = plan_drives(spec)
        n_workers = spec.workers if workers is None else workers
        jobs = plan_jobs(spec, tmp, train, test, chunk=15)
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
            "generator": "undemon.synth.writer.generate",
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
                "kitti_stereo_pairs": spec.stereo_pairs,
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
        write_text(tmp / "manifest.json", json.dumps(manifest, indent=2) + "\n", durable=False)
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


# --------------------------------------------------------------------------------------------------
# The KITTI-shaped world
# --------------------------------------------------------------------------------------------------


def _write_image(stem: Path, image: np.ndarray, image_ext: str) -> None:
    if image_ext == "jpg":
        write_rgb_jpeg(stem.with_name(f"{stem.name}.jpg"), image, quality=KITTI_JPEG_QUALITY, durable=False)
    else:
        write_rgb_png(_png(stem), image, durable=False)


def _run_kitti_job(job: KittiJob) -> int:
    """Render and write one job's frames; returns the number of stereo frames rendered."""
    root = Path(job.root)
    wid = kitti_world_id(job.kind, job.folder)
    if job.kind == "kitti_stereo":
        index = job.length
        rig = kitti_rig(stereo_date(index))
        world, poses = make_drive(job.seed, wid + index, STEREO_MULTIVIEW[1] + 1)
        stereo = StereoLayout(root)
        for frame in job.frames:
            rng = np.random.default_rng([job.seed, wid + index, frame, 2])
            views = render_native(world, poses[frame], rig, job.render_scale, rng)
            _write_image(stereo.image_stem(job.folder, 2, index, frame), views.left, job.image_ext)
            _write_image(stereo.image_stem(job.folder, 3, index, frame), views.right, job.image_ext)
            if frame == STEREO_KEY_FRAME:
                occ, noc = stereo_disparities(views.depth_left, views.depth_right, rig.fx, rig.baseline)
                write_uint16_png(stereo.disparity(job.folder, index, occluded=True), occ, durable=False)
                write_uint16_png(stereo.disparity(job.folder, index), noc, durable=False)
        return len(job.frames)
    if job.kind == "raw":
        rig = kitti_rig(drive_date(job.folder))
        layout_raw = RawLayout(root)
    else:
        rig = odometry_rig(int(job.folder))
        layout_odo = OdometryLayout(root)
    world, poses = make_drive(job.seed, wid, job.length)
    for frame in job.frames:
        rng = np.random.default_rng([job.seed, wid, frame, 2])
        views = render_native(world, poses[frame], rig, job.render_scale, rng)
        if job.kind == "raw":
            for cam, image in ((2, views.left), (3, views.right)):
                _write_image(layout_raw.image_stem(job.folder, cam, frame), image, job.image_ext)
            if frame in job.scans:
                scan = scan_rig_lidar(world, poses[frame], rig, KITTI_LIDAR_STEP, KITTI_LIDAR_FOV)
                write_velodyne(layout_raw.velodyne(job.folder, frame), scan, durable=False)
        else:
            for cam, image in ((2, views.left), (3, views.right)):
                _write_image(layout_odo.image_stem(job.folder, cam, frame), image, job.image_ext)
    return len(job.frames)


def _write_kitti_metadata(tmp: Path, plan: KittiPlan, spec: KittiWorldSpec) -> None:
    """Calibrations, odometry poses/times, and the filtered split lists."""
    raw = RawLayout(tmp / SUBTREES["raw"])
    dates = sorted({drive_date(folder) for kind, folder in plan.frames if kind == "raw"})
    for date in dates:
        rig = kitti_rig(date)
        write_calib_file(raw.cam_to_cam(date), cam_to_cam_entries(rig), durable=False)
        write_calib_file(raw.velo_to_cam(date), velo_to_cam_entries(rig), durable=False)
    odometry = OdometryLayout(tmp / SUBTREES["odometry"])
    stereo = StereoLayout(tmp / SUBTREES["kitti_stereo"])
    for (kind, folder), length in sorted(plan.lengths.items()):
        if kind == "odometry":
            seq = int(folder)
            rig = odometry_rig(seq) if seq in ODOMETRY_SEQUENCES else kitti_rig("2011_09_30")
            calib = [(f"P{c}", format_numbers(rig.P_rect(c).reshape(-1), ".12e")) for c in range(4)]
            calib.append(("Tr", format_numbers(rig.velo_to_cam[:3].reshape(-1), ".12e")))
            write_calib_file(odometry.calib(folder), calib, durable=False)
            wid = kitti_world_id(kind, folder)
            rng = np.random.default_rng([spec.seed, wid, 3])
            steps = 1.0 / FRAME_RATE + rng.uniform(-0.003, 0.003, length - 1)
            write_times(odometry.times(folder), np.concatenate([[0.0], np.cumsum(steps)]), durable=False)
            _, poses = make_drive(spec.seed, wid, length)
            write_poses(odometry.poses(folder), np.linalg.inv(poses[0]) @ poses, durable=False)
        elif kind == "kitti_stereo":
            index = length
            write_calib_file(
                stereo.calib(folder.split(":")[0], index),
                cam_to_cam_entries(kitti_rig(stereo_date(index))),
                durable=False,
            )
    for name, (kind, lines, _) in plan.lists.items():
        tree = tmp / SUBTREES[kind]
        write_split_file(tree / "splits" / name, lines, durable=False)


def _kitti_spec_dict(spec: KittiWorldSpec) -> dict:
    return {**asdict(spec), "splits": list(spec.splits)}


def generate_kitti(root: str | Path, spec: KittiWorldSpec, workers: int = 1) -> dict:
    """Write a KITTI-shaped world for ``spec`` under ``root`` (unless it is there); returns its manifest.

    ``root/raw`` is a KITTI raw tree (the lists' date and drive folders, per-date calibration like the
    real one, every kept frame at its date's native size plus the neighbours that exist in the real
    drive, a Velodyne scan per kept frame), ``root/odometry`` an odometry tree (``sequences/XX`` at the
    sequence's size, ``poses/XX.txt`` and ``times.txt`` for every frame of the real sequence, images for
    the kept ones), ``root/kitti_stereo`` a KITTI 2015 ``training/`` tree (images, ``disp_noc_0``,
    ``disp_occ_0``, ``calib_cam_to_cam``). Each tree has ``splits/<name>``: the copy of each given list
    with exactly the lines it covers. ``manifest.json`` (written last) records the spec, counts and the
    generation time per frame. Idempotent and atomic like :func:`generate`.
    """
    spec.validate()
    root = Path(root)
    manifest_path = root / "manifest.json"
    if manifest_path.exists():
        manifest = read_manifest(root)
        if manifest.get("kind") != "kitti" or manifest.get("spec") != _kitti_spec_dict(spec):
            raise DataError(
                manifest_path,
                "holds another world (a different preset or KITTI-shaped spec); use another output folder"
                " or delete this one",
            )
        return manifest
    if root.exists() and any(root.iterdir()):
        raise DataError(root, "exists, is not empty and has no manifest.json; refusing to write into it")
    started, usage = time.perf_counter(), MachineUsage.now()
    plan = plan_kitti(spec)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.partial-{secrets.token_hex(6)}"
    tmp.mkdir()
    try:
        jobs = kitti_jobs(plan, tmp, spec, chunk=8)
        if workers > 1:
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                rendered = sum(pool.imap_unordered(_run_kitti_job, jobs))
        else:
            rendered = sum(_run_kitti_job(job) for job in jobs)
        _write_kitti_metadata(tmp, plan, spec)
        seconds, cpu = time.perf_counter() - started, MachineUsage.now().cpu_seconds - usage.cpu_seconds
        manifest = {
            "format_version": KITTI_FORMAT_VERSION,
            "generator": "undemon.synth.writer.generate_kitti",
            "kind": "kitti",
            "complete": True,
            "spec": _kitti_spec_dict(spec),
            "splits": {
                name: {"tree": SUBTREES[kind], "path": f"splits/{name}", "lines": len(lines), "of": total}
                for name, (kind, lines, total) in plan.lists.items()
            },
            "counts": {
                "stereo_frames_rendered": rendered,
                "velodyne_scans": sum(len(v) for v in plan.scans.values()),
                "drives": sorted(
                    {f"{kind}:{folder}" for kind, folder in plan.frames if kind != "kitti_stereo"}
                ),
            },
            "drive_lengths": {
                f"{kind}:{folder}": length
                for (kind, folder), length in sorted(plan.lengths.items())
                if kind != "kitti_stereo"
            },
            "size": _tree_size(tmp),
            "generation_seconds": round(seconds, 2),
            "generation_cpu_seconds": round(cpu, 2),
            "seconds_per_frame": round(seconds / max(rendered, 1), 4),
            "cpu_seconds_per_frame": round(cpu / max(rendered, 1), 4),
            "workers": workers,
        }
        write_text(tmp / "manifest.json", json.dumps(manifest, indent=2) + "\n", durable=False)
        if root.exists():
            root.rmdir()
        os.rename(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest

"""The KITTI-shaped world (real drive names, frames, per-date sizes and calibrations), read back through the
real readers, the DataModule with the shipped lists' filtered copies, and ``undemon-kitti``."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from undemon.cli.kitti import archives_text
from undemon.cli.kitti import main as kitti_main
from undemon.data.datamodule import StereoDataModule
from undemon.kitti.calib import load_odometry_calib, load_raw_calib
from undemon.kitti.files import read_image_size, read_poses
from undemon.kitti.layout import RawLayout
from undemon.kitti.lidar import generate_depth_map
from undemon.kitti.splits import parse_split_file, shipped_split
from undemon.synth.drives import kitti_drive_world
from undemon.synth.planner import KittiWorldSpec
from undemon.synth.renderer import render_frame
from undemon.synth.rig import KITTI_DATES, kitti_rig
from undemon.synth.writer import generate_kitti

REPO = Path(__file__).resolve().parents[1]
TRAIN_LIST = "eigen_full/train_files.txt"


def manifest(world: Path) -> dict:
    return json.loads((world / "manifest.json").read_text())


def test_the_filtered_lists_are_exactly_the_covered_lines(kitti_world: Path) -> None:
    info = manifest(kitti_world)["splits"]
    for name, entry in info.items():
        original = parse_split_file(shipped_split(name))
        kept = parse_split_file(kitti_world / entry["tree"] / entry["path"])
        assert entry["lines"] == len(kept) and entry["of"] == len(original)
        # Recomputed independently: the first drive of the list, 2 of its frames (raw: the first and the
        # last it names; odometry, KITTI 2015: the first two), every line of those frames, in list order.
        drive = original[0].folder
        frames = sorted({e.frame for e in original if e.folder == drive})
        chosen = {frames[0], frames[-1]} if original[0].kind == "raw" else set(frames[:2])
        expected = [(e.folder, e.frame, e.cam) for e in original if e.folder == drive and e.frame in chosen]
        assert [(e.folder, e.frame, e.cam) for e in kept] == expected, name
    train = parse_split_file(kitti_world / "raw/splits" / TRAIN_LIST)
    # The first drive of eigen_full train: frame 0 and its last frame 4662, each with an l and an r line.
    assert {(e.folder, e.frame) for e in train} == {
        ("2011_10_03/2011_10_03_drive_0034_sync", 0),
        ("2011_10_03/2011_10_03_drive_0034_sync", 4662),
    }


def test_native_sizes_and_calibrations_are_kitti_like(kitti_world: Path) -> None:
    raw = RawLayout(kitti_world / "raw")
    dates = sorted(p.name for p in raw.root.iterdir() if p.name.startswith("2011_"))
    assert dates  # the covered drives' dates
    for date in dates:
        calib = load_raw_calib(raw.date_dir(date))
        camera = KITTI_DATES[date]
        assert calib.image_size == (camera.height, camera.width)
        assert calib.focal == pytest.approx(camera.fx)
        assert 707 <= calib.focal <= 722 and 0.529 < calib.baseline < 0.539
        # R_rect_00 is a rotation of a few mrad, not the identity, as in real KITTI.
        angle = np.arccos((np.trace(calib.R_rect_00[:3, :3]) - 1) / 2)
        assert 0.005 < angle < 0.02
        for drive in (p for p in raw.date_dir(date).iterdir() if p.is_dir()):
            for image in (drive / "image_02/data").iterdir():
                assert read_image_size(image) == calib.image_size
    odometry = load_odometry_calib(kitti_world / "odometry/sequences/09")
    assert odometry.focal == pytest.approx(KITTI_DATES["2011_09_30"].fx)
    assert len(read_poses(kitti_world / "odometry/poses/09.txt")) == 1591  # the real sequence's length
    sizes = {read_image_size(p) for p in (kitti_world / "kitti_stereo/training/image_2").iterdir()}
    assert sizes <= {(c.height, c.width) for c in KITTI_DATES.values()}


def test_drive_ends_have_no_file_beyond_them(kitti_world: Path) -> None:
    drive = kitti_world / "raw/2011_10_03/2011_10_03_drive_0034_sync"
    frames = sorted(int(p.stem) for p in (drive / "image_02/data").iterdir())
    # Frame 0 (no t-1) and 4662, the drive's last frame in every shipped list (no t+1), with the
    # neighbours that exist; Velodyne scans for the listed frames only.
    assert frames == [0, 1, 4661, 4662]
    assert sorted(int(p.stem) for p in (drive / "velodyne_points/data").iterdir()) == [0, 4662]
    assert manifest(kitti_world)["drive_lengths"]["raw:2011_10_03/2011_10_03_drive_0034_sync"] == 4663


def test_lidar_ground_truth_matches_the_rendered_depth(kitti_world: Path) -> None:
    """The LiDAR path of the protocol (P_rect · R_rect_00 · Tr_velo_to_cam, round-1 pixels) lands each
    point on the pixel whose rendered camera depth it measured: R_rect_00 and the written Tr agree."""
    folder = "2011_10_03/2011_10_03_drive_0034_sync"
    raw = RawLayout(kitti_world / "raw")
    length = manifest(kitti_world)["drive_lengths"][f"raw:{folder}"]
    world, poses = kitti_drive_world(0, "raw", folder, length)
    rig = kitti_rig("2011_10_03")
    _, depth = render_frame(world, poses[0] @ rig.cam_to_cam0(2), rig)
    gt = generate_depth_map(raw.date_dir("2011_10_03"), raw.velodyne(folder, 0), vel_depth=False)
    valid = (gt > 0) & np.isfinite(depth)
    assert valid.sum() > 5000
    rel = np.abs(gt[valid] - depth[valid]) / depth[valid]
    assert np.median(rel) < 0.01  # a point lies up to half a pixel off the pixel centre it is rounded to


@pytest.mark.parametrize("num_frames", [1, 2, 3])
def test_the_datamodule_reads_the_filtered_shipped_lists(
    kitti_world: Path, num_frames: int, caplog: pytest.LogCaptureFixture
) -> None:
    dm = StereoDataModule(
        {
            "dataset": {"_target_": "undemon.data.datasets.KittiRawDataset"},
            "root": str(kitti_world / "raw"),
            "train_split": f"splits/{TRAIN_LIST}",
            "val_split": "splits/eigen_full/val_files.txt",
            "test_split": "splits/eigen/test_files.txt",
            "height": 64,
            "width": 192,
            "num_frames": num_frames,
            "batch_size": 2,
            "num_workers": 0,
            "pin_memory": False,
        }
    )
    with caplog.at_level(logging.INFO, logger="undemon.data.datasets"):
        dm.setup("fit")
        dm.setup("test")
    train = dm.datasets["train"]
    # Frame 0 lacks t-1 (num_frames 3), frame 4662 lacks t+1 (2 and 3): each has an l and an r line.
    expected = {1: 0, 2: 2, 3: 4}[num_frames]
    assert getattr(train, "boundary_samples", 0) == expected
    if num_frames > 1:
        assert any(
            f"{expected} of 4 samples sit at a drive's first or last frame" in m for m in caplog.messages
        )
    batch = next(iter(dm.train_dataloader()))
    assert batch["left"].shape == (2, 3, 64, 192)
    if num_frames > 1:
        assert batch["source_valid"].shape == (2, num_frames - 1)
        valid = torch.cat([train[i]["source_valid"] for i in range(len(train))])
        assert int((~valid).sum()) == expected
    val = next(iter(dm.val_dataloader()))
    assert all(
        gt.shape == tuple(n) for gt, n in zip(val["gt_depth"], val["native_size"].tolist(), strict=True)
    )
    test = dm.datasets["test"]
    assert len(test) == 2 and "sources" not in test[0]


def test_jpeg_worlds_are_read_with_image_ext_jpg(tmp_path: Path) -> None:
    spec = KittiWorldSpec(
        splits=("pkg://eigen/test_files.txt",), drives=1, frames_per_drive=1, neighbours=False,
        image_ext="jpg", render_scale=0.1,
    )  # fmt: skip
    generate_kitti(tmp_path / "w", spec)
    images = sorted((tmp_path / "w/raw/2011_09_26/2011_09_26_drive_0002_sync/image_02/data").iterdir())
    assert [p.name for p in images] == ["0000000000.jpg"]
    dm = StereoDataModule(
        {
            "dataset": {"_target_": "undemon.data.datasets.KittiRawDataset", "image_ext": "jpg"},
            "root": str(tmp_path / "w/raw"),
            "test_split": "splits/eigen/test_files.txt",
            "height": 64,
            "width": 192,
            "num_workers": 0,
            "batch_size": 1,
        }
    )
    dm.setup("test")
    assert dm.datasets["test"][0]["gt_depth"].shape == (375, 1242)
    assert kitti_main(["check", "--root", str(tmp_path / "w/raw"), "--test", "splits/eigen/test_files.txt",
                       "--image-ext", "png"]) == 1  # fmt: skip
    # A second generate with the same spec is a no-op; another spec is refused.
    assert generate_kitti(tmp_path / "w", spec)["spec"]["image_ext"] == "jpg"
    with pytest.raises(Exception, match="holds another world"):
        generate_kitti(tmp_path / "w", KittiWorldSpec(splits=spec.splits))


def _check(world: Path, capsys: pytest.CaptureFixture) -> tuple[int, str]:
    status = kitti_main(
        [
            "check",
            "--root",
            str(world / "raw"),
            "--train",
            f"splits/{TRAIN_LIST}",
            "--val",
            "splits/eigen_full/val_files.txt",
            "--test",
            "splits/eigen/test_files.txt",
            "--num-frames",
            "3",
        ]
    )
    return status, capsys.readouterr().out


def test_check_reports_nothing_missing_then_names_a_deleted_image(
    kitti_world: Path, capsys: pytest.CaptureFixture
) -> None:
    status, out = _check(kitti_world, capsys)
    assert status == 0, out
    assert re.search(r"complete: 0 of \d+ referenced files missing", out)
    # Frame 0 has no t-1 and frame 4662 no t+1: 2 drive ends x (l, r lines) = 4, not missing.
    assert re.search(r"2011_10_03/2011_10_03_drive_0034_sync\s+4\s+8 / 8\s+4", out), out
    victim = kitti_world / "raw/2011_10_03/2011_10_03_drive_0034_sync/image_03/data/0000004661.png"
    moved = victim.with_name("moved.tmp")
    victim.rename(moved)  # the t-1 of the last frame, inside the drive: genuinely missing
    try:
        status, out = _check(kitti_world, capsys)
    finally:
        moved.rename(victim)
    assert status == 1
    assert "missing: 2011_10_03/2011_10_03_drive_0034_sync/image_03/data/0000004661.png" in out
    assert "INCOMPLETE: 1 of" in out
    velo = kitti_world / "raw/2011_09_26/2011_09_26_drive_0002_sync/velodyne_points/data/0000000000.bin"
    velo.rename(velo.with_suffix(".tmp"))
    try:
        status, out = _check(kitti_world, capsys)
    finally:
        velo.with_suffix(".tmp").rename(velo)
    assert status == 1 and f"missing: {velo.relative_to(kitti_world / 'raw')}" in out


def test_check_the_45200_line_list_names_whole_missing_drives(kitti_world: Path, capsys) -> None:
    status = kitti_main(["check", "--root", str(kitti_world / "raw"), "--train", f"pkg://{TRAIN_LIST}"])
    out = capsys.readouterr().out
    assert status == 1
    assert "45200 lines, 33 drives" in out
    assert "missing: 2011_09_26/2011_09_26_drive_0001_sync (the whole drive:" in out
    assert re.search(r"checked in \d+\.\d s", out)


def test_the_shipped_archive_list_is_derived_from_the_split_files() -> None:
    shipped = (REPO / "docs/kitti_archives.txt").read_text()
    assert shipped == archives_text()
    assert "2011_09_26_calib.zip" in shipped and "2011_09_26_drive_0002_sync.zip" in shipped

"""KITTI readers and datasets against small hand-written KITTI-format trees and the real split lists."""

from __future__ import annotations

import collections
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from undemon.data.base import mirror_intrinsics, resize_intrinsics_pixel_centres
from undemon.data.datasets import (
    KittiOdometryDataset,
    KittiRawDataset,
    KittiStereo2015Dataset,
    collate,
)
from undemon.errors import DataError
from undemon.kitti.calib import load_odometry_calib, load_raw_calib, read_calib_file
from undemon.kitti.files import load_image, load_velodyne, read_poses, read_uint16_png, resolve_image
from undemon.kitti.frames import source_offsets
from undemon.kitti.splits import SHIPPED_SPLITS_DIR, parse_split_file

# Real 2011_09_26 rectified projections (KITTI raw calib_cam_to_cam.txt).
P2_REAL = "7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03"  # noqa: E501
P3_REAL = "7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03"  # noqa: E501
R_RECT = "9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01"  # noqa: E501

# The small fixture camera: native 40x124 (H x W).
NATIVE = (40, 124)
FX, CX, CY = 72.15377, 60.95593, 17.2854
DATE, DRIVE = "2011_09_26", "2011_09_26/2011_09_26_drive_0001_sync"


def calib_text(width: int, height: int, fx: float, cx: float, cy: float, tx2: float, tx3: float) -> str:
    def proj(tx: float) -> str:
        return f"{fx} 0 {cx} {fx * tx} 0 {fx} {cy} 0 0 0 1 0"

    return (
        "calib_time: 09-Jan-2012 13:57:47\n"
        "corner_dist: 9.950000e-02\n"
        f"S_rect_02: {width} {height}\nR_rect_00: 1 0 0 0 1 0 0 0 1\n"
        f"P_rect_02: {proj(tx2)}\nP_rect_03: {proj(tx3)}\n"
    )


def frame_image(seed: int, size: tuple[int, int] = NATIVE) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*size, 3), dtype=np.uint8)


def write_raw_tree(root: Path, frames: range = range(5), lines: list[str] | None = None) -> Path:
    """A one-drive KITTI raw tree (calib, image_02/03, velodyne, dense GT) and its split file."""
    date_dir = root / DATE
    date_dir.mkdir(parents=True)
    # Camera 2 sits 0.06 m left of cam 0 and camera 3 0.47 m right of it: baseline 0.53 m.
    (date_dir / "calib_cam_to_cam.txt").write_text(calib_text(NATIVE[1], NATIVE[0], FX, CX, CY, 0.06, -0.47))
    (date_dir / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 -0.08 -0.27\n")
    drive = root / DRIVE
    for cam in (2, 3):
        (drive / f"image_0{cam}" / "data").mkdir(parents=True)
        (drive / "proj_depth" / "groundtruth" / f"image_0{cam}").mkdir(parents=True)
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    for f in frames:
        for cam in (2, 3):
            Image.fromarray(frame_image(10 * f + cam)).save(
                drive / f"image_0{cam}" / "data" / f"{f:010d}.png"
            )
            depth = np.full(NATIVE, (f + cam) * 256, dtype=np.uint16)
            depth[0, :] = np.arange(NATIVE[1], dtype=np.uint16)  # a ramp to see mirroring
            Image.fromarray(depth).save(
                drive / "proj_depth" / "groundtruth" / f"image_0{cam}" / f"{f:010d}.png"
            )
        np.zeros((3, 4), np.float32).tofile(drive / "velodyne_points" / "data" / f"{f:010d}.bin")
    split = root / "split.txt"
    split.write_text("\n".join(lines or [f"{DRIVE} 2 l", f"{DRIVE} 3 r"]) + "\n")
    return split


def raw_dataset(root: Path, split: Path, **kwargs) -> KittiRawDataset:
    kwargs.setdefault("num_frames", 3)
    return KittiRawDataset(root, split, 32, 64, **kwargs)


# --------------------------------------------------------------------------------------------------
# calibration
# --------------------------------------------------------------------------------------------------


def test_read_calib_file_numbers_and_strings(tmp_path: Path) -> None:
    path = tmp_path / "calib.txt"
    path.write_text(
        "calib_time: 09-Jan-2012 13:57:47\nK_00: 1.0 -2.5e+01 3\n\nS_00: 1.392000e+03 5.120000e+02\n"
    )
    calib = read_calib_file(path)
    assert calib["calib_time"] == "09-Jan-2012 13:57:47"
    np.testing.assert_array_equal(calib["K_00"], [1.0, -25.0, 3.0])
    assert calib["K_00"].dtype == np.float64
    np.testing.assert_array_equal(calib["S_00"], [1392.0, 512.0])


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("a: 1 2\nno colon here\n", 2, "expected 'key: values'"),
        ("a: 1 2\nb: 1.2.3 4\n", 2, "cannot parse numbers"),
        ("a: 1\n\na: 2\n", 3, "repeated (first at line 1)"),
    ],
)
def test_read_calib_file_errors_name_file_and_line(tmp_path: Path, text: str, line: int, needle: str) -> None:
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(text)
    with pytest.raises(DataError, match=re.escape(needle)) as err:
        read_calib_file(path)
    assert str(err.value).startswith(f"{path}:{line}:")


def test_read_calib_file_missing(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="calibration file not found") as err:
        read_calib_file(tmp_path / "nope.txt")
    assert err.value.path == str(tmp_path / "nope.txt")


def test_load_raw_calib_real_values(tmp_path: Path) -> None:
    (tmp_path / "calib_cam_to_cam.txt").write_text(
        f"calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 1.242000e+03 3.750000e+02\nR_rect_00: {R_RECT}\n"
        f"P_rect_02: {P2_REAL}\nP_rect_03: {P3_REAL}\n"
    )
    (tmp_path / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: -0.004 -0.076 -0.27\n")
    calib = load_raw_calib(tmp_path)
    assert calib.focal == 721.5377
    # b2 = 44.85728 / -721.5377, b3 = -339.5242 / -721.5377 (monodepth's calib baseline).
    assert calib.baseline == pytest.approx(339.5242 / 721.5377 + 44.85728 / 721.5377, abs=1e-12)
    assert calib.baseline == pytest.approx(0.5327, abs=1e-4)
    np.testing.assert_allclose(calib.K, [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    assert calib.image_size == (375, 1242)
    assert (
        calib.R_rect_00.shape == (4, 4)
        and calib.R_rect_00[3, 3] == 1
        and calib.R_rect_00[0, 1] == 9.837760e-03
    )
    np.testing.assert_allclose(calib.Tr_velo_to_cam[:3, 3], [-0.004, -0.076, -0.27])
    np.testing.assert_allclose(calib.Tr_velo_to_cam[3], [0, 0, 0, 1])
    # cam0 -> cam2 is the translation K⁻¹·P[:, 3] (t_z = P[2, 3], t_x corrected by cx·t_z).
    t_z = 2.745884e-03
    np.testing.assert_allclose(
        calib.cam0_to_cam(2)[:3, 3],
        [(44.85728 - 609.5593 * t_z) / 721.5377, (2.163791e-01 - 172.854 * t_z) / 721.5377, t_z],
    )


def test_load_raw_calib_without_p_rect_02(tmp_path: Path) -> None:
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(f"R_rect_00: {R_RECT}\nP_rect_03: {P3_REAL}\n")
    with pytest.raises(DataError, match="missing required key 'P_rect_02'") as err:
        load_raw_calib(tmp_path)
    assert err.value.path == str(path)


def test_load_raw_calib_wrong_count(tmp_path: Path) -> None:
    (tmp_path / "calib_cam_to_cam.txt").write_text(
        f"R_rect_00: {R_RECT}\nP_rect_02: 1 2 3\nP_rect_03: {P3_REAL}\n"
    )
    with pytest.raises(DataError, match="'P_rect_02': expected 12 numbers, got 3 numbers"):
        load_raw_calib(tmp_path)


def test_load_odometry_calib(tmp_path: Path) -> None:
    p = "718.856 0 607.1928 {} 0 718.856 185.2157 0 0 0 1 0"
    (tmp_path / "calib.txt").write_text(
        f"P0: {p.format(0)}\nP1: {p.format(-386.1448)}\nP2: {p.format(45.38225)}\nP3: {p.format(-337.2877)}\n"
        "Tr: 0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27\n"
    )
    calib = load_odometry_calib(tmp_path)
    assert calib.focal == 718.856
    assert calib.baseline == pytest.approx((337.2877 + 45.38225) / 718.856)
    np.testing.assert_array_equal(calib.R_rect_00, np.eye(4))
    np.testing.assert_allclose(calib.Tr_velo_to_cam[:3, 3], [0, -0.08, -0.27])


def test_resize_intrinsics_pixel_centres_hand_value() -> None:
    K = np.array([[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    out = resize_intrinsics_pixel_centres(K, (375, 1242), (256, 512))
    sx, sy = 512 / 1242, 256 / 375
    np.testing.assert_allclose(out[0], [721.5377 * sx, 0, 610.0593 * sx - 0.5])
    np.testing.assert_allclose(out[1], [0, 721.5377 * sy, 173.354 * sy - 0.5])
    np.testing.assert_allclose(out[:2], [[297.44549, 0, 250.98982], [0, 492.56974, 117.84300]], atol=1e-5)
    # The image centre stays the centre: (W-1)/2 maps to (W'-1)/2.
    centre = np.array([[1.0, 0, 620.5], [0, 1, 187.0], [0, 0, 1]])
    np.testing.assert_allclose(
        resize_intrinsics_pixel_centres(centre, (375, 1242), (256, 512))[:2, 2], [255.5, 127.5]
    )
    np.testing.assert_allclose(mirror_intrinsics(K, 1242)[0, 2], 1241 - 609.5593)


def test_read_poses(tmp_path: Path) -> None:
    path = tmp_path / "00.txt"
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.1 0 1 0 0.2 0 0 1 0.9\n")
    poses = read_poses(path)
    assert poses.shape == (2, 4, 4)
    np.testing.assert_allclose(poses[1, :3, 3], [0.1, 0.2, 0.9])
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.1\n")
    with pytest.raises(DataError, match="expected 12 numbers") as err:
        read_poses(path)
    assert str(err.value).startswith(f"{path}:2:")


# --------------------------------------------------------------------------------------------------
# split lists
# --------------------------------------------------------------------------------------------------


def test_real_eigen_test_split(shared_splits: Path, tmp_path: Path) -> None:
    path = shared_splits / "eigen_test_files.txt"
    entries = parse_split_file(path)
    assert len(entries) == 697
    assert all(e.kind == "raw" and e.cam == 2 for e in entries)
    assert (entries[0].folder, entries[0].frame, entries[0].line) == (
        "2011_09_26/2011_09_26_drive_0002_sync",
        69,
        1,
    )
    assert (entries[-1].folder, entries[-1].frame, entries[-1].line) == (
        "2011_10_03/2011_10_03_drive_0047_sync",
        768,
        697,
    )
    per_date = collections.Counter(e.folder.split("/")[0] for e in entries)
    assert per_date == {
        "2011_09_26": 522,
        "2011_09_28": 25,
        "2011_09_29": 25,
        "2011_09_30": 75,
        "2011_10_03": 50,
    }
    assert len({e.folder for e in entries}) == 28
    dataset = KittiRawDataset(tmp_path, path, 256, 512)
    first = dataset.image_stem(dataset.entries[0], 2, 0)
    assert (
        Path(f"{first}.png")
        == tmp_path / "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png"
    )
    assert dataset.image_stem(dataset.entries[-1], 3, 0) == (
        tmp_path / "2011_10_03/2011_10_03_drive_0047_sync/image_03/data/0000000768"
    )
    # The package ships the same list (runtime code reads the shipped copy).
    assert (SHIPPED_SPLITS_DIR / "eigen/test_files.txt").read_bytes() == path.read_bytes()


def test_monodepth_format_lists_match_monodepth2(shared_splits: Path) -> None:
    md1 = parse_split_file(shared_splits / "monodepth_eigen_test_files.txt")
    md2 = parse_split_file(shared_splits / "eigen_test_files.txt")
    assert [(e.kind, e.folder, e.frame, e.cam) for e in md1] == [
        (e.kind, e.folder, e.frame, e.cam) for e in md2
    ]
    stereo = parse_split_file(shared_splits / "kitti_stereo_2015_test_files.txt")
    assert [(e.kind, e.folder, e.frame) for e in stereo] == [
        ("kitti_stereo", "training", i) for i in range(200)
    ]
    odom = parse_split_file(shared_splits / "odom_test_files_09.txt")
    assert len(odom) == 1590 and (odom[0].kind, odom[0].folder, odom[-1].frame) == ("odometry", "09", 1589)


def test_shipped_split_copies_equal_shared(shared_splits: Path) -> None:
    pairs = {
        "eigen_full/train_files.txt": "eigen_full_train_files.txt",
        "eigen_full/val_files.txt": "eigen_full_val_files.txt",
        "kitti_stereo/test_files.txt": "kitti_stereo_2015_test_files.txt",
        "odometry/test_files_09.txt": "odom_test_files_09.txt",
        "odometry/test_files_10.txt": "odom_test_files_10.txt",
    }
    for shipped, shared in pairs.items():
        assert (SHIPPED_SPLITS_DIR / shipped).read_bytes() == (shared_splits / shared).read_bytes(), shipped


def test_split_formats_and_sides(tmp_path: Path) -> None:
    path = tmp_path / "s.txt"
    path.write_text("2011_09_26/d_sync 12 l\n2011_09_26/d_sync 0000000013 r\n2011_09_26/d_sync 14 3\n")
    entries = parse_split_file(path)
    assert [(e.frame, e.cam) for e in entries] == [(12, 2), (13, 3), (14, 3)]
    path.write_text("9 0 l\n10 5 r\n")
    assert [(e.kind, e.folder, e.frame, e.cam) for e in parse_split_file(path)] == [
        ("odometry", "09", 0, 2),
        ("odometry", "10", 5, 3),
    ]
    path.write_text("training/image_2/000007_10.png training/image_3/000007_10.png\n")
    assert parse_split_file(path, format="monodepth")[0].frame == 7


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("2011_09_26/d_sync 1 l\n2011_09_26/d_sync 2\n", 2, "expected monodepth2 format"),
        ("2011_09_26/d_sync 1 l\n2011_09_26/d_sync two l\n", 2, "got '2011_09_26/d_sync two l'"),
        ("2011_09_26/d_sync 1 l\n2011_09_26/d_sync 2 x\n", 2, "<l|r|2|3>"),
        ("2011_09_26/d_sync 1 l\n\n2011_09_26/d_sync 2 l\n", 2, "expected monodepth2 format"),
        ("9 1 l\n9 -1 l\n", 2, "expected odometry format"),
        ("a/image_02/data/1.jpg a/image_03/data/2.jpg\n", 1, "expected monodepth format"),
        ("a/image_02/data/1.jpg a/image_02/data/1.jpg\n", 1, "expected monodepth format"),
        ("just_one_field\n", 1, "unknown split format"),
    ],
)
def test_malformed_split_lines(tmp_path: Path, text: str, line: int, needle: str) -> None:
    path = tmp_path / "train_files.txt"
    path.write_text(text)
    with pytest.raises(DataError, match=re.escape(needle)) as err:
        parse_split_file(path)
    assert str(err.value).startswith(f"{path}:{line}:")


def test_empty_split_file(tmp_path: Path) -> None:
    (tmp_path / "s.txt").write_text("\n")
    with pytest.raises(DataError, match="split file is empty"):
        parse_split_file(tmp_path / "s.txt")


# --------------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------------


def test_resolve_image_extensions(tmp_path: Path) -> None:
    Image.fromarray(frame_image(0)).save(tmp_path / "a.jpg")
    assert resolve_image(tmp_path / "a", "auto") == tmp_path / "a.jpg"
    assert resolve_image(tmp_path / "a", "jpg") == tmp_path / "a.jpg"
    with pytest.raises(DataError, match="image not found") as err:
        resolve_image(tmp_path / "a", "png")
    assert err.value.path == str(tmp_path / "a.png")
    with pytest.raises(DataError, match=r"b\.png: image not found \(nor .*b\.jpg\)"):
        resolve_image(tmp_path / "b", "auto")


def test_load_image_values_and_area_resize(tmp_path: Path) -> None:
    pixels = frame_image(3, (4, 6))
    Image.fromarray(pixels).save(tmp_path / "x.png")
    img = load_image(tmp_path / "x.png")
    assert img.shape == (3, 4, 6) and img.dtype == torch.float32
    np.testing.assert_allclose(img.permute(1, 2, 0).numpy(), pixels / 255.0, atol=1e-7)
    small = load_image(tmp_path / "x.png", (2, 3))
    expected = pixels.astype(np.float64).reshape(2, 2, 3, 2, 3).mean(axis=(1, 3)) / 255.0  # 2x2 block means
    np.testing.assert_allclose(small.permute(1, 2, 0).numpy(), expected, atol=1 / 255)


@pytest.mark.parametrize("suffix", ["png", "jpg"])
def test_load_image_corrupt_and_truncated(tmp_path: Path, suffix: str) -> None:
    garbage = tmp_path / f"garbage.{suffix}"
    garbage.write_bytes(b"this is not an image at all" * 10)
    with pytest.raises(DataError, match="corrupt or truncated image") as err:
        load_image(garbage)
    assert err.value.path == str(garbage)
    good = tmp_path / f"good.{suffix}"
    Image.fromarray(frame_image(1, (64, 64))).save(good)
    truncated = tmp_path / f"truncated.{suffix}"
    truncated.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(DataError, match="corrupt or truncated image") as err:
        load_image(truncated)
    assert err.value.path == str(truncated)
    with pytest.raises(DataError, match="image not found"):
        load_image(tmp_path / f"missing.{suffix}")


def test_load_velodyne(tmp_path: Path) -> None:
    points = np.arange(12, dtype=np.float32).reshape(3, 4)
    points.tofile(tmp_path / "0.bin")
    np.testing.assert_array_equal(load_velodyne(tmp_path / "0.bin"), points)
    (tmp_path / "1.bin").write_bytes(points.tobytes()[:20])
    with pytest.raises(DataError, match="20 bytes is not a multiple of 16") as err:
        load_velodyne(tmp_path / "1.bin")
    assert err.value.path == str(tmp_path / "1.bin")


def test_read_uint16_png(tmp_path: Path) -> None:
    values = np.array([[0, 256, 513], [65535, 1, 0]], dtype=np.uint16)
    Image.fromarray(values).save(tmp_path / "d.png")
    np.testing.assert_array_equal(read_uint16_png(tmp_path / "d.png"), values / np.float32(256))
    Image.fromarray(values.astype(np.uint8)).save(tmp_path / "d8.png")
    with pytest.raises(DataError, match="expected a 16-bit single-channel PNG, got PIL mode 'L'"):
        read_uint16_png(tmp_path / "d8.png")


def test_source_offsets() -> None:
    assert source_offsets(1) == () and source_offsets(2) == (1,) and source_offsets(3) == (-1, 1)
    assert source_offsets(5) == (-2, -1, 1, 2)
    with pytest.raises(ValueError, match="num_frames"):
        source_offsets(4)


# --------------------------------------------------------------------------------------------------
# datasets
# --------------------------------------------------------------------------------------------------


def test_raw_dataset_sample(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path)
    dataset = raw_dataset(tmp_path, split)
    sample = dataset[0]
    assert sample["left"].shape == (3, 32, 64) and sample["right"].shape == (3, 32, 64)
    assert sample["sources"].shape == (2, 3, 32, 64) and sample["sources_right"].shape == (2, 3, 32, 64)
    image_dir = tmp_path / DRIVE
    torch.testing.assert_close(
        sample["left"], load_image(image_dir / "image_02/data/0000000002.png", (32, 64))
    )
    torch.testing.assert_close(
        sample["right"], load_image(image_dir / "image_03/data/0000000002.png", (32, 64))
    )
    # Sources ordered t-1, t+1.
    torch.testing.assert_close(
        sample["sources"][0], load_image(image_dir / "image_02/data/0000000001.png", (32, 64))
    )
    torch.testing.assert_close(
        sample["sources"][1], load_image(image_dir / "image_02/data/0000000003.png", (32, 64))
    )
    torch.testing.assert_close(
        sample["sources_right"][1], load_image(image_dir / "image_03/data/0000000003.png", (32, 64))
    )
    sx, sy = 64 / 124, 32 / 40
    expected_K = torch.tensor(
        [[FX * sx, 0, (CX + 0.5) * sx - 0.5], [0, FX * sy, (CY + 0.5) * sy - 0.5], [0, 0, 1]]
    )
    torch.testing.assert_close(sample["K"], expected_K)
    assert sample["baseline"].item() == pytest.approx(0.53)
    assert sample["index"].item() == 0 and sample["native_size"].tolist() == list(NATIVE)
    assert sample["native_focal"].item() == pytest.approx(FX)
    assert "gt_depth" not in sample


def test_raw_dataset_right_line_is_mirrored(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path)
    sample = raw_dataset(tmp_path, split, with_gt=True, gt_source="dense")[1]  # "<drive> 3 r"
    image_dir = tmp_path / DRIVE
    torch.testing.assert_close(
        sample["left"], load_image(image_dir / "image_03/data/0000000003.png", (32, 64)).flip(-1)
    )
    torch.testing.assert_close(
        sample["right"], load_image(image_dir / "image_02/data/0000000003.png", (32, 64)).flip(-1)
    )
    torch.testing.assert_close(
        sample["sources"][0], load_image(image_dir / "image_03/data/0000000002.png", (32, 64)).flip(-1)
    )
    sx = 64 / 124
    assert sample["K"][0, 2].item() == pytest.approx((123 - CX + 0.5) * sx - 0.5, abs=1e-4)
    # GT of camera 3, mirrored like the image: the top-row ramp now runs right to left.
    assert sample["gt_depth"].shape == NATIVE
    assert sample["gt_depth"][1, 0].item() == pytest.approx(3 + 3)
    assert sample["gt_depth"][0, 0].item() == pytest.approx((NATIVE[1] - 1) / 256)


def test_raw_dataset_dense_gt(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path)
    sample = raw_dataset(tmp_path, split, num_frames=1, with_gt=True, gt_source="dense")[0]
    assert sample["gt_depth"].dtype == torch.float32 and sample["gt_depth"].shape == NATIVE
    assert sample["gt_depth"][5, 5].item() == 4.0  # (frame 2 + cam 2) · 256 / 256
    assert sample["gt_focal"].item() == pytest.approx(FX)
    assert "gt_depth" not in raw_dataset(tmp_path, split, with_gt=True, gt_source="none")[0]


def test_raw_dataset_drive_ends_fill_the_missing_neighbour(tmp_path: Path, caplog) -> None:
    # Frames 0..4 on disk: frame 0 has no t-1, frame 4 no t+1 (the drive's ends), frame 2 has both.
    split = write_raw_tree(tmp_path, lines=[f"{DRIVE} 2 l", f"{DRIVE} 0 l", f"{DRIVE} 4 r"])
    with caplog.at_level("INFO", logger="undemon.data.datasets"):
        dataset = raw_dataset(tmp_path, split)
    assert dataset.boundary_samples == 2
    assert [r.getMessage() for r in caplog.records if "drive's first or last frame" in r.getMessage()] == [
        f"KittiRawDataset ({split}): 2 of 3 samples sit at a drive's first or last frame; their missing"
        " neighbours are filled with the target frame and add no temporal loss term (num_frames=3)"
    ]
    dataset.check_files()
    image_dir = tmp_path / DRIVE
    first = dataset[1]
    assert first["source_valid"].tolist() == [False, True]
    torch.testing.assert_close(first["sources"][0], first["left"])  # filled with the target
    torch.testing.assert_close(
        first["sources"][1], load_image(image_dir / "image_02/data/0000000001.png", (32, 64))
    )
    torch.testing.assert_close(first["sources_right"][0], first["right"])
    last = dataset[2]  # a camera-3 line: mirrored, t+1 = 5 does not exist
    assert last["source_valid"].tolist() == [True, False]
    torch.testing.assert_close(last["sources"][1], last["left"])
    assert dataset[0]["source_valid"].tolist() == [True, True]
    # num_frames=2 reads t+1 only: frame 4 is the one boundary sample.
    two = raw_dataset(tmp_path, split, num_frames=2)
    assert two.boundary_samples == 1 and two[2]["source_valid"].tolist() == [False]
    assert raw_dataset(tmp_path, split, num_frames=1).boundary_samples == 0
    assert "source_valid" not in raw_dataset(tmp_path, split, num_frames=1)[0]


def test_raw_dataset_missing_neighbour_inside_the_drive_names_file_and_line(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path, lines=[f"{DRIVE} 2 l", f"{DRIVE} 3 l"])
    missing = tmp_path / DRIVE / "image_03/data/0000000004.png"
    missing.unlink()  # inside the drive's range 0..4: a genuinely missing file, not a drive end
    dataset = raw_dataset(tmp_path, split)
    assert dataset.boundary_samples == 0
    dataset[0]
    with pytest.raises(DataError, match=r"temporal neighbour t\+1 of this line is missing") as err:
        dataset[1]
    assert str(err.value).startswith(f"{split}:2:") and str(missing) in str(err.value)
    assert "span frames 0..4" in str(err.value)
    with pytest.raises(DataError) as err:
        dataset.check_files()
    assert str(err.value).startswith(f"{split}:2:")
    assert len(raw_dataset(tmp_path, split, num_frames=1)) == 2  # fine without neighbours


def test_raw_dataset_missing_image_names_file_and_line(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path)
    missing = tmp_path / DRIVE / "image_03/data/0000000002.png"
    missing.unlink()
    with pytest.raises(DataError, match=rf"image not found \(nor .*\); listed in {split}:1") as err:
        raw_dataset(tmp_path, split, num_frames=1)[0]
    assert err.value.path == str(missing)


def test_raw_dataset_corrupt_image(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path)
    bad = tmp_path / DRIVE / "image_02/data/0000000003.png"
    bad.write_bytes(b"\x89PNG garbage")
    with pytest.raises(DataError, match="corrupt") as err:
        raw_dataset(tmp_path, split)[0]  # frame 3 is the t+1 source of line 1
    assert err.value.path == str(bad)


def test_raw_dataset_size_mismatch_with_calib(tmp_path: Path) -> None:
    split = write_raw_tree(tmp_path)
    calib = tmp_path / DATE / "calib_cam_to_cam.txt"
    calib.write_text(calib.read_text().replace(f"S_rect_02: {NATIVE[1]} {NATIVE[0]}", "S_rect_02: 1242 375"))
    with pytest.raises(DataError, match=r"but S_rect_02 in .* says 375x1242"):
        raw_dataset(tmp_path, split)[0]


def test_raw_dataset_rejects_other_kinds(tmp_path: Path) -> None:
    split = tmp_path / "s.txt"
    split.write_text("9 0 l\n")
    with pytest.raises(DataError, match="needs raw entries") as err:
        KittiRawDataset(tmp_path, split, 32, 64)
    assert str(err.value).startswith(f"{split}:1:")


def write_odometry_tree(root: Path, poses: np.ndarray) -> Path:
    seq = root / "sequences" / "04"
    p = "50 0 31.5 {} 0 50 9.5 0 0 0 1 0"
    seq.mkdir(parents=True)
    (seq / "calib.txt").write_text(
        f"P0: {p.format(0)}\nP1: {p.format(-27)}\nP2: {p.format(3)}\nP3: {p.format(-24)}\n"
    )
    for cam in (2, 3):
        (seq / f"image_{cam}").mkdir()
        for f in range(len(poses)):
            Image.fromarray(frame_image(f, (20, 64))).save(seq / f"image_{cam}" / f"{f:06d}.png")
    (root / "poses").mkdir()
    (root / "poses" / "04.txt").write_text("\n".join(" ".join(map(str, P[:3].ravel())) for P in poses) + "\n")
    split = root / "test.txt"
    split.write_text("4 1 l\n4 2 r\n")
    return split


def rot_y(a: float) -> np.ndarray:
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def test_odometry_relative_poses_move_points_between_frames(tmp_path: Path) -> None:
    poses = np.tile(np.eye(4), (4, 1, 1))
    for i in range(4):
        poses[i, :3, :3] = rot_y(0.1 * i)
        poses[i, :3, 3] = [0.3 * i, 0.05 * i, 1.0 * i]
    split = write_odometry_tree(tmp_path, poses)
    dataset = KittiOdometryDataset(tmp_path, split, 32, 64, num_frames=3, with_gt=True)
    world = np.array([2.0, -1.0, 9.0, 1.0])
    # Camera c of frame i sees world point W at E_c·P_i⁻¹·W, with E_c the cam0 -> cam c translation.
    for index, cam, tx in ((0, 2, 3 / 50), (1, 3, -24 / 50)):
        sample = dataset[index]
        entry = dataset.entries[index]
        mirror = np.diag([-1.0, 1, 1, 1]) if cam == 3 else np.eye(4)
        E = np.eye(4)
        E[0, 3] = tx

        def seen(frame: int, E=E, mirror=mirror) -> np.ndarray:
            return mirror @ E @ np.linalg.solve(poses[frame], world)

        assert sample["gt_poses"].shape == (2, 4, 4)
        for k, offset in enumerate((-1, 1)):
            moved = sample["gt_poses"][k].double().numpy() @ seen(entry.frame)
            np.testing.assert_allclose(moved, seen(entry.frame + offset), atol=1e-5)
    assert sample["baseline"].item() == pytest.approx(27 / 50)


def test_odometry_pose_file_too_short(tmp_path: Path) -> None:
    split = write_odometry_tree(tmp_path, np.tile(np.eye(4), (4, 1, 1)))
    (tmp_path / "poses" / "04.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 2)
    with pytest.raises(DataError, match=r"no pose for frame 2 \(file has 2 poses\)"):
        KittiOdometryDataset(tmp_path, split, 32, 64, num_frames=3, with_gt=True)[0]


def test_odometry_test_list_is_read_as_pairs(tiny_dataset: Path) -> None:
    # monodepth2's lists (and the synthetic world's) name the pairs (i, i+1): the last line's t+1 exists.
    root = tiny_dataset / "odometry"
    dataset = KittiOdometryDataset(root, root / "test_files_09.txt", 32, 64, num_frames=2, with_gt=True)
    poses = read_poses(root / "poses" / "09.txt")
    assert len(dataset) == len(poses) - 1
    last = dataset[len(dataset) - 1]
    assert last["sources"].shape == (1, 3, 32, 64) and last["gt_poses"].shape == (1, 4, 4)


def test_kitti_stereo_dataset_gt(tmp_path: Path) -> None:
    training = tmp_path / "training"
    for sub in ("image_2", "image_3", "disp_noc_0", "calib_cam_to_cam"):
        (training / sub).mkdir(parents=True)
    for cam in (2, 3):
        Image.fromarray(frame_image(cam, (20, 64))).save(training / f"image_{cam}" / "000005_10.png")
    disp = np.zeros((20, 64), np.uint16)
    disp[:, 10:] = 8 * 256  # 8 px
    Image.fromarray(disp).save(training / "disp_noc_0" / "000005_10.png")
    (training / "calib_cam_to_cam" / "000005.txt").write_text(calib_text(64, 20, 40.0, 31.5, 9.5, 0.0, -0.5))
    split = tmp_path / "test_files.txt"
    split.write_text("training/image_2/000005_10.jpg training/image_3/000005_10.jpg\n")
    sample = KittiStereo2015Dataset(tmp_path, split, 32, 64, with_gt=True)[0]
    assert sample["gt_disp"].shape == (20, 64) and sample["gt_disp"][0, 10].item() == 8.0
    assert sample["gt_depth"][0, 10].item() == pytest.approx(40.0 * 0.5 / 8) and sample["gt_depth"][0, 0] == 0
    assert sample["gt_focal"].item() == 40.0 and sample["baseline"].item() == pytest.approx(0.5)
    batch = collate([sample, sample])
    assert isinstance(batch["gt_disp"], list) and len(batch["gt_disp"]) == 2
    assert (
        batch["left"].shape == (2, 3, 32, 64)
        and batch["K"].shape == (2, 3, 3)
        and batch["index"].shape == (2,)
    )


def test_collate_rejects_mismatched_samples() -> None:
    with pytest.raises(ValueError, match="different keys"):
        collate([{"a": torch.zeros(1)}, {"b": torch.zeros(1)}])


@pytest.mark.parametrize(
    ("mode", "suffix"), [("RGB", ".png"), ("RGBA", ".png"), ("L", ".png"), ("RGB", ".jpg"), ("L", ".jpg")]
)
def test_fast_decode_gives_pils_pixels_and_tensors(tmp_path: Path, mode: str, suffix: str) -> None:
    from undemon.kitti import files

    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, (40, 124, {"RGB": 3, "RGBA": 4, "L": 1}[mode]), dtype=np.uint8)
    path = tmp_path / f"x{suffix}"
    Image.fromarray(pixels.squeeze(-1) if mode == "L" else pixels, mode).save(path, quality=92)
    pil = np.asarray(files.read_image(path))
    fast = files.decode_rgb(path)
    assert fast.dtype == np.uint8 and fast.shape == (40, 124, 3)
    np.testing.assert_array_equal(fast, pil)
    np.testing.assert_array_equal(files.decode_rgb(path, fast=False), pil)
    for size in (None, (32, 64)):
        torch.testing.assert_close(
            files.rgb_to_tensor(fast, size),
            files.image_to_tensor(files.read_image(path), size),
            rtol=0,
            atol=0,
        )


def test_fast_decode_is_used_when_installed() -> None:
    from undemon.kitti import files

    pytest.importorskip("simplejpeg")
    pytest.importorskip("pyspng")
    assert set(files._FAST) == {"jpg", "png"}


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_fast_decode_of_a_truncated_file_is_pils_error(tmp_path: Path, suffix: str) -> None:
    from undemon.kitti import files

    path = tmp_path / f"x{suffix}"
    Image.fromarray(frame_image(1)).save(path, quality=92)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DataError, match="corrupt or truncated image") as err:
        files.decode_rgb(path)
    assert err.value.path == str(path)
    with pytest.raises(DataError, match="image not found"):
        files.decode_rgb(tmp_path / f"missing{suffix}")

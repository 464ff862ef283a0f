"""Eigen-split depth evaluation: hand-computed errors, crops, clamping, post-processing, Velodyne GT."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from reference import reference_depth_map

from undemon.errors import DataError
from undemon.eval.baseline import resize_mean_depth, train_set_mean_depth
from undemon.eval.metrics import DepthMetrics, compute_depth_errors, crop_box, crop_mask
from undemon.inference import disparity_to_depth_at_gt, post_process_disparity
from undemon.kitti.lidar import (
    GtLocation,
    cached_gt_depths,
    generate_depth_map,
    gt_cache_path,
    load_gt_depths,
    save_gt_depths,
)
from undemon.kitti.splits import SplitEntry

# --------------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------------


def test_errors_on_four_pixels_by_hand() -> None:
    # diff = gt - pred = [-1, 0, 2, 1]; ratio max(gt/pred, pred/gt) = [2, 1, 2, 1.25].
    gt = torch.tensor([1.0, 2.0, 4.0, 5.0])
    pred = torch.tensor([2.0, 2.0, 2.0, 4.0])
    errors = {k: float(v) for k, v in compute_depth_errors(gt, pred).items()}
    expected = {
        "abs_rel": (1 / 1 + 0 + 2 / 4 + 1 / 5) / 4,  # 0.425
        "sq_rel": (1 / 1 + 0 + 4 / 4 + 1 / 5) / 4,  # 0.55
        "rmse": math.sqrt((1 + 0 + 4 + 1) / 4),
        "rmse_log": math.sqrt((2 * math.log(2) ** 2 + math.log(1.25) ** 2) / 4),
        "a1": 1 / 4,  # 1.25 itself is not < 1.25
        "a2": 2 / 4,
        "a3": 2 / 4,  # 2 > 1.25**3 = 1.953125
    }
    assert errors == pytest.approx(expected, abs=1e-12)


def test_perfect_prediction_has_zero_error() -> None:
    gt = torch.tensor([3.0, 7.5, 42.0])
    errors = compute_depth_errors(gt, gt.clone())
    assert [float(errors[k]) for k in ("abs_rel", "sq_rel", "rmse", "rmse_log")] == [0, 0, 0, 0]
    assert [float(errors[k]) for k in ("a1", "a2", "a3")] == [1, 1, 1]


def test_metric_averages_images_not_pixels() -> None:
    # Image A: one valid pixel, abs rel 0.5. Image B: three valid pixels, abs rel 0.
    gt_a = torch.tensor([[10.0, 0.0], [0.0, 0.0]])
    gt_b = torch.tensor([[10.0, 10.0], [10.0, 0.0]])
    pred = torch.full((2, 2), 10.0)
    pred_a = pred.clone()
    pred_a[0, 0] = 5.0
    metric = DepthMetrics(crop="none")
    metric.update([pred_a, pred], [gt_a, gt_b])
    assert float(metric.compute()["abs_rel"]) == pytest.approx(0.25)  # (0.5 + 0) / 2
    pooled = float(compute_depth_errors(torch.tensor([10.0] * 4), torch.tensor([5.0, 10, 10, 10]))["abs_rel"])
    assert pooled == pytest.approx(0.125)  # what pixel pooling would report instead


def test_prediction_clamp_and_gt_mask_both_move_with_the_cap() -> None:
    gt = torch.tensor([[70.0, 40.0]])
    pred = torch.tensor([[100.0, 60.0]])
    m80 = DepthMetrics(crop="none", max_depth=80.0)
    m80.update([pred], [gt])
    # pred clamped to 80: |70-80|/70 and |40-60|/40.
    assert float(m80.compute()["abs_rel"]) == pytest.approx((10 / 70 + 20 / 40) / 2)
    m50 = DepthMetrics(crop="none", max_depth=50.0)
    m50.update([pred], [gt])
    # gt = 70 leaves the mask, pred 60 is clamped to 50: |40-50|/40.
    assert float(m50.compute()["abs_rel"]) == pytest.approx(10 / 40)


def test_images_without_valid_pixels_are_counted_not_averaged() -> None:
    metric = DepthMetrics(crop="garg", keep_per_image=True)
    gt_outside_crop = torch.zeros(10, 10)
    gt_outside_crop[0, 0] = 5.0  # row 0 is above the Garg crop
    good = torch.full((10, 10), 5.0)
    metric.update(torch.stack([good * 2, good]), torch.stack([gt_outside_crop, good]), index=[7, 3])
    assert metric.counts() == {"num_images": 1, "num_skipped": 1}
    assert float(metric.compute()["abs_rel"]) == 0.0
    rows = metric.per_image()
    assert [r["index"] for r in rows] == [3, 7]  # sorted by split index
    assert rows[0]["abs_rel"] == 0.0 and math.isnan(rows[1]["abs_rel"])


def test_median_scaling_uses_the_numpy_median() -> None:
    gt = torch.full((1, 4), 2.5)
    pred = torch.tensor([[1.0, 2.0, 3.0, 10.0]])  # np.median = 2.5 -> ratio 1 (torch.median would say 2)
    metric = DepthMetrics(crop="none", median_scaling=True)
    metric.update([pred], [gt])
    assert float(metric.compute()["abs_rel"]) == pytest.approx((1.5 + 0.5 + 0.5 + 7.5) / 4 / 2.5)
    scaled = DepthMetrics(crop="none", median_scaling=True)
    scaled.update([gt * 3], [gt])
    assert float(scaled.compute()["abs_rel"]) == pytest.approx(0.0)


def test_states_merge_like_ddp() -> None:
    gts = [torch.full((3, 4), float(v)) for v in (5, 10, 20)]
    preds = [g * s for g, s in zip(gts, (1.1, 0.7, 1.4), strict=True)]
    whole = DepthMetrics(crop="none")
    whole.update(preds, gts)
    part_a, part_b = DepthMetrics(crop="none"), DepthMetrics(crop="none")
    part_a.update(preds[:2], gts[:2])
    part_b.update(preds[2:], gts[2:])
    part_a.merge_state(part_b)
    for key, value in whole.compute().items():
        assert float(part_a.compute()[key]) == pytest.approx(float(value), abs=1e-15)


# --------------------------------------------------------------------------------------------------
# Crops
# --------------------------------------------------------------------------------------------------

# (H, W) -> Garg box, Eigen box, from the reference table (§1.2).
KITTI_CROPS = {
    (375, 1242): ((153, 371, 44, 1197), (124, 342, 44, 1197)),
    (370, 1224): ((151, 366, 43, 1180), (122, 337, 43, 1180)),
    (374, 1238): ((152, 370, 44, 1193), (124, 341, 44, 1193)),
    (370, 1226): ((151, 366, 44, 1181), (122, 337, 44, 1181)),
    (376, 1241): ((153, 372, 44, 1196), (124, 343, 44, 1196)),
}


@pytest.mark.parametrize("size", list(KITTI_CROPS))
def test_crop_boxes_for_kitti_sizes(size: tuple[int, int]) -> None:
    garg, eigen = KITTI_CROPS[size]
    assert crop_box(*size, "garg") == garg
    assert crop_box(*size, "eigen") == eigen
    assert crop_box(*size, "none") == (0, size[0], 0, size[1])


def test_crop_mask_matches_box() -> None:
    mask = crop_mask(370, 1224, "garg")
    rows, cols = torch.nonzero(mask, as_tuple=True)
    box = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)
    assert box == (151, 366, 43, 1180)
    assert int(mask.sum()) == (366 - 151) * (1180 - 43)
    with pytest.raises(ValueError, match="crop"):
        crop_box(10, 10, "garg_crop")


@pytest.mark.parametrize("crop", ["garg", "eigen", "none"])
def test_image_errors_equal_the_full_size_crop_mask(crop: str) -> None:
    """The crop box is sliced before masking; the errors are those of a full-size crop mask to the bit."""
    from undemon.eval.metrics import error_vector

    gen = torch.Generator().manual_seed(0)
    gt = torch.rand(375, 1242, generator=gen) * 100  # beyond 80 m too
    gt[torch.rand(375, 1242, generator=gen) < 0.9] = 0.0  # sparse, like LiDAR
    pred = torch.rand(375, 1242, generator=gen) * 90
    mask = (gt > 1e-3) & (gt < 80.0) & crop_mask(375, 1242, crop)
    expected = error_vector(gt[mask].double(), pred[mask].double().clamp(1e-3, 80.0))
    got = DepthMetrics(crop=crop).image_errors(pred, gt)
    assert got is not None and torch.equal(got, expected)


# --------------------------------------------------------------------------------------------------
# Disparity -> depth, post-processing
# --------------------------------------------------------------------------------------------------


def test_disparity_resized_bilinearly_then_scaled_by_gt_width() -> None:
    # align_corners=False upsampling of [1, 2] to 4 columns: centres at -0.25, 0.25, 0.75, 1.25 of the
    # source grid -> [1, 1.25, 1.75, 2] (clamped at the border), times W_gt = 4 px.
    disp = torch.tensor([[1.0, 2.0]]) / 100
    depth = disparity_to_depth_at_gt(disp, (1, 4), focal=10.0, baseline=0.4)
    disp_px = torch.tensor([1.0, 1.25, 1.75, 2.0]) * 4 / 100
    torch.testing.assert_close(depth[0], 4.0 / disp_px)


def test_zero_disparity_becomes_zero_depth_then_min_depth() -> None:
    disp = torch.tensor([[0.0, 0.1]])
    depth = disparity_to_depth_at_gt(disp, (1, 2), focal=10.0, baseline=1.0)
    assert depth[0, 0] == 0.0
    metric = DepthMetrics(crop="none")
    metric.update([depth], [torch.tensor([[5.0, 0.0]])])
    assert float(metric.compute()["abs_rel"]) == pytest.approx((5.0 - 1e-3) / 5.0)  # clamped to 1e-3


def test_post_processing_ramp_values() -> None:
    # W = 41: x = k/40. Left ramp L = 1 for k <= 2, 0.5 at k = 3, 0 from k = 4; right ramp mirrored.
    disp = torch.ones(1, 2, 41)
    flipped_input = torch.full((1, 2, 41), 3.0)  # flipped back: 3 everywhere; average 2
    out = post_process_disparity(disp, flipped_input)[0, 0]
    expected = {0: 3.0, 2: 3.0, 3: 2.5, 4: 2.0, 20: 2.0, 36: 2.0, 37: 1.5, 38: 1.0, 40: 1.0}
    assert {k: float(out[k]) for k in expected} == pytest.approx(expected, abs=1e-6)


def test_post_processing_flips_the_second_prediction_back() -> None:
    disp = torch.zeros(1, 1, 41)
    flipped_input = torch.arange(41.0).reshape(1, 1, 41)  # flipped back: 40 - k
    out = post_process_disparity(disp, flipped_input)[0, 0]
    assert float(out[0]) == pytest.approx(40.0)  # k = 0: the flipped-back value only
    assert float(out[3]) == pytest.approx(0.5 * 37 + 0.5 * 18.5)  # half flipped-back, half the mean
    assert float(out[20]) == pytest.approx(10.0)  # mean of 0 and 20
    assert float(out[40]) == pytest.approx(0.0)  # the original only


# --------------------------------------------------------------------------------------------------
# Velodyne ground truth
# --------------------------------------------------------------------------------------------------

# Hand-made rig: LiDAR (x fwd, y left, z up) -> camera (x right, y down, z fwd) with T_z = -0.25, so camera
# depth = LiDAR x - 0.25; f = 10, cx = 4, cy = 3, image 6 x 8. A point at LiDAR x = 10.25 projects to
# u = 4 - y, v = 3 - z; pixel = round(.) - 1.
CAM_TO_CAM = """calib_time: 09-Jan-2012 13:57:47
S_rect_02: 8 6
R_rect_00: 1 0 0 0 1 0 0 0 1
P_rect_02: 10 0 4 0 0 10 3 0 0 0 1 0
P_rect_03: 10 0 4 -5.4 0 10 3 0 0 0 1 0
"""
VELO_TO_CAM = """calib_time: 15-Mar-2012 11:37:16
R: 0 -1 0 0 0 -1 1 0 0
T: 0 0 -0.25
"""
POINTS = [
    (10.25, 0.0, 0.0),  # u=4, v=3 -> pixel (row 2, col 3), LiDAR x 10.25
    (5.25, 0.0, 0.0),  # same pixel, nearer (w=5: u=4, v=3) -> the minimum 5.25 wins
    (-5.0, 0.0, 0.0),  # behind the LiDAR (would also land on (2, 3)): dropped by x >= 0
    (10.25, 1.5, 0.0),  # u = 2.5 -> numpy rounds half to even -> 2 - 1 = col 1, row 2
    (10.25, -5.0, 0.0),  # u = 9 -> col 8 = W: outside
    (10.25, 3.4, 2.6),  # u = 0.6 -> col 0, v = 0.4 -> row -1: outside
    (10.25, 3.4, 1.6),  # u = 0.6 -> col 0, v = 1.4 -> row 0
]


def write_rig(tmp_path: Path) -> tuple[Path, Path]:
    date = tmp_path / "2011_01_01"
    date.mkdir()
    (date / "calib_cam_to_cam.txt").write_text(CAM_TO_CAM)
    (date / "calib_velo_to_cam.txt").write_text(VELO_TO_CAM)
    scan = np.array([(*p, 0.5) for p in POINTS], dtype="<f4")
    velo = date / "scan.bin"
    scan.tofile(velo)
    return date, velo


def test_velodyne_depth_map_by_hand(tmp_path: Path) -> None:
    date, velo = write_rig(tmp_path)
    expected = np.zeros((6, 8), dtype=np.float32)
    expected[2, 3], expected[2, 1], expected[0, 0] = 5.25, 10.25, 10.25
    depth = generate_depth_map(date, velo)
    assert depth.dtype == np.float32 and depth.shape == (6, 8)
    np.testing.assert_allclose(depth, expected, rtol=0, atol=1e-6)


def test_velodyne_camera_z_is_the_lidar_depth_minus_the_offset(tmp_path: Path) -> None:
    date, velo = write_rig(tmp_path)
    expected = np.zeros((6, 8), dtype=np.float32)
    expected[2, 3], expected[2, 1], expected[0, 0] = 5.0, 10.0, 10.0
    np.testing.assert_allclose(generate_depth_map(date, velo, vel_depth=False), expected, atol=1e-6)


def test_velodyne_image_shape_override(tmp_path: Path) -> None:
    date, velo = write_rig(tmp_path)
    depth = generate_depth_map(date, velo, image_shape=(3, 3))
    assert depth.shape == (3, 3) and depth[2, 1] == 10.25 and depth[0, 0] == 10.25  # col 3 now outside
    assert np.count_nonzero(depth) == 2


def _kitti_size_scans(date: Path, scans: int, seed: int, cx_shift: float = 0.0) -> list[Path]:
    """A 375x1242 KITTI-like calibration in ``date`` and ``scans`` random 120k-point scans (360°, 3-80 m,
    plus points between the LiDAR and the camera plane, which project mirrored, and points at x = 0)."""
    from undemon.kitti.calib import write_calib_file
    from undemon.kitti.files import write_velodyne
    from undemon.synth.rig import cam_to_cam_entries, make_rig, velo_to_cam_entries

    rig = make_rig(375, 1242)
    entries = cam_to_cam_entries(rig)
    if cx_shift:
        entries = [
            (k, " ".join(str(float(x) + (cx_shift if i == 2 else 0.0)) for i, x in enumerate(v.split())))
            if k.startswith("P_rect")
            else (k, v)
            for k, v in entries
        ]
    write_calib_file(date / "calib_cam_to_cam.txt", entries)
    write_calib_file(date / "calib_velo_to_cam.txt", velo_to_cam_entries(rig))
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(scans):
        n = 120_000
        azimuth, elevation = rng.uniform(-np.pi, np.pi, n), np.deg2rad(rng.uniform(-24.8, 2.0, n))
        distance = rng.uniform(3.0, 80.0, n)
        xyz = distance[:, None] * np.stack(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], 1
        )
        xyz[:500, 0] = rng.uniform(0.0, 0.3, 500)  # in front of the LiDAR, around the camera plane
        xyz[500:520, 0] = 0.0
        path = date / f"{i:010d}.bin"
        write_velodyne(path, np.concatenate([xyz, rng.uniform(0, 1, (n, 1))], 1).astype(np.float32))
        paths.append(path)
    return paths


@pytest.mark.parametrize("vel_depth", [True, False])
def test_fast_depth_map_equals_the_plain_recipe_at_kitti_size(tmp_path: Path, vel_depth: bool) -> None:
    """The fast path (float32 minimum on flat indices, staged filters) gives the plain recipe's maps
    bit for bit, including duplicates (several points per pixel) and the image-size override."""
    for velo in _kitti_size_scans(tmp_path, scans=3, seed=0):
        fast = generate_depth_map(tmp_path, velo, vel_depth=vel_depth)
        plain = reference_depth_map(tmp_path, velo, vel_depth=vel_depth)
        assert fast.dtype == np.float32 and fast.shape == (375, 1242)
        assert 10_000 < np.count_nonzero(fast) < 20_000
        np.testing.assert_array_equal(fast, plain)
    for cam, shape in ((3, None), (2, (200, 600))):
        np.testing.assert_array_equal(
            generate_depth_map(tmp_path, velo, cam=cam, vel_depth=vel_depth, image_shape=shape),
            reference_depth_map(tmp_path, velo, cam=cam, vel_depth=vel_depth, image_shape=shape),
        )


def test_depth_map_reads_an_edited_calibration_again(tmp_path: Path) -> None:
    """The projection is parsed once per date, but an edited calibration file is read again."""
    (velo,) = _kitti_size_scans(tmp_path, scans=1, seed=1)
    before = generate_depth_map(tmp_path, velo)
    calib = tmp_path / "calib_cam_to_cam.txt"
    stat = calib.stat()
    _kitti_size_scans(tmp_path, scans=0, seed=1, cx_shift=7.0)  # cx 7 px further right
    os.utime(calib, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    after = generate_depth_map(tmp_path, velo)
    assert not np.array_equal(before, after)
    np.testing.assert_array_equal(after, reference_depth_map(tmp_path, velo))


def test_gt_archive_is_sparse_and_reads_monodepth2_layout(tmp_path: Path) -> None:
    maps = [np.zeros((4, 5), np.float32), np.zeros((2, 3), np.float32)]
    maps[0][1, 2], maps[0][3, 4], maps[1][0, 0] = 7.5, 80.25, 1.0
    save_gt_depths(tmp_path / "ours.npz", maps)
    with np.load(tmp_path / "ours.npz", allow_pickle=False) as archive:  # no pickled objects
        assert archive["counts"].tolist() == [2, 1] and archive["depth"].tolist() == [7.5, 80.25, 1.0]
    for loaded, expected in zip(load_gt_depths(tmp_path / "ours.npz"), maps, strict=True):
        np.testing.assert_array_equal(loaded, expected)
    ragged = np.empty(2, dtype=object)
    ragged[0], ragged[1] = maps
    np.savez_compressed(tmp_path / "md2.npz", data=ragged)  # monodepth2's export_gt_depths.py layout
    for loaded, expected in zip(load_gt_depths(tmp_path / "md2.npz"), maps, strict=True):
        np.testing.assert_array_equal(loaded, expected)
    np.savez(
        tmp_path / "bad.npz",
        shapes=np.array([[4, 5]]),
        counts=np.array([3]),
        index=np.array([1]),
        depth=np.array([1.0], np.float32),
    )
    with pytest.raises(DataError, match=r"bad\.npz.*counts add up to 3"):
        load_gt_depths(tmp_path / "bad.npz")
    np.savez(
        tmp_path / "out.npz",
        shapes=np.array([[4, 5]]),
        counts=np.array([1]),
        index=np.array([20]),
        depth=np.array([1.0], np.float32),
    )
    with pytest.raises(DataError, match="outside its 4x5 map"):
        load_gt_depths(tmp_path / "out.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match=r"junk\.npz.*not a ground-truth depth archive"):
        load_gt_depths(tmp_path / "junk.npz")


def test_gt_cache_round_trip_and_key(tmp_path: Path) -> None:
    date, velo = write_rig(tmp_path)
    drive = date / "2011_01_01_drive_0001_sync" / "velodyne_points" / "data"
    drive.mkdir(parents=True)
    velo.replace(drive / "0000000005.bin")
    entry = SplitEntry("raw", "2011_01_01/2011_01_01_drive_0001_sync", 5, 2, 1)
    location = GtLocation.from_entry(tmp_path, entry)
    split = tmp_path / "split.txt"
    split.write_text("2011_01_01/2011_01_01_drive_0001_sync 5 l\n")
    cache = gt_cache_path(tmp_path / "cache", split, tmp_path, "lidar_x")
    assert cache != gt_cache_path(tmp_path / "cache", split, tmp_path, "camera_z")
    depths = cached_gt_depths([location], cache, "lidar_x")
    assert cache.is_file() and [p.name for p in cache.parent.iterdir()] == [cache.name]  # no temp left
    np.testing.assert_array_equal(load_gt_depths(cache)[0], depths[0])
    split.write_text("2011_01_01/2011_01_01_drive_0001_sync 5 l\n2011_01_01/2011_01_01_drive_0001_sync 5 l\n")
    assert gt_cache_path(tmp_path / "cache", split, tmp_path, "lidar_x") != cache


def test_ragged_gt_archive(tmp_path: Path) -> None:
    maps = [np.ones((2, 3), np.float32), np.full((4, 5), 2.0, np.float32), np.zeros((4, 5), np.float32)]
    save_gt_depths(tmp_path / "gt.npz", maps)
    loaded = load_gt_depths(tmp_path / "gt.npz")
    assert [m.shape for m in loaded] == [(2, 3), (4, 5), (4, 5)]
    np.testing.assert_array_equal(loaded[1], maps[1])


# --------------------------------------------------------------------------------------------------
# Train-set mean baseline
# --------------------------------------------------------------------------------------------------


def test_train_set_mean_depth() -> None:
    first = torch.tensor([[2.0, 0.0], [4.0, 0.0]])
    second = torch.tensor([[4.0, 0.0], [0.0, 90.0]])  # 90 m is beyond max_depth: not valid
    mean = train_set_mean_depth([first, second])
    global_mean = (2 + 4 + 4) / 3
    torch.testing.assert_close(mean, torch.tensor([[3.0, global_mean], [4.0, global_mean]]))
    assert resize_mean_depth(mean, (4, 4)).shape == (4, 4)
    with pytest.raises(ValueError, match="one size"):
        train_set_mean_depth([first, torch.zeros(3, 3)])

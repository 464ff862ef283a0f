"""KITTI 2015 stereo evaluation: D1-all by hand, depth from disparity, the width->focal table."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from undemon.config import MD1_STEREO_BASELINE
from undemon.eval.stereo import WIDTH_TO_FOCAL, StereoMetrics, d1_all
from undemon.kitti.calib import load_cam_to_cam_calib


def test_d1_all_one_bad_pixel_of_four() -> None:
    gt = torch.tensor([[30.0, 40.0], [60.0, 20.0]])
    pred = torch.tensor(
        [
            [33.0, 37.1],  # 3.0 px and 10 %: bad | 2.9 px (7.25 %): not bad
            [60.5, 20.0],  # small errors: not bad
        ]
    )
    assert d1_all(gt, pred) == pytest.approx(25.0)


def test_d1_all_thresholds_are_inclusive_and_both_required() -> None:
    gt = torch.tensor([[60.0, 80.0, 20.0, 0.0]])
    pred = torch.tensor(
        [
            [
                63.0,  # 3 px = exactly 5 %: bad with MD1's ">="
                83.9,  # 3.9 px = 4.875 %: not bad (fails the 5 % test)
                22.9,  # 2.9 px = 14.5 %: not bad (fails the 3 px test)
                50.0,  # invalid GT: ignored
            ]
        ]
    )
    assert d1_all(gt, pred) == pytest.approx(100 / 3)
    with pytest.raises(ValueError, match="no valid"):
        d1_all(torch.zeros(2, 2), torch.ones(2, 2))


def test_stereo_metrics_by_hand() -> None:
    # GT 10 px everywhere on a 2x4 image; prediction 20 px expressed as a fraction of width (20/4) at a
    # lower model resolution (1x2): constant maps survive the bilinear resize.
    gt = torch.full((2, 4), 10.0)
    pred = torch.full((1, 2), 20.0 / 4)
    metric = StereoMetrics()
    metric.update([pred], [gt], focal=[8.0], baseline=0.5)
    result = {k: float(v) for k, v in metric.compute().items()}
    # depths: gt 8·0.5/10 = 0.4 m, pred 0.2 m -> abs rel 0.5; every pixel 10 px (100 %) off -> D1 100 %.
    assert result["abs_rel"] == pytest.approx(0.5)
    assert result["rmse"] == pytest.approx(0.2)
    assert result["d1_all"] == pytest.approx(100.0)
    assert result["a1"] == 0.0 and result["a2"] == 0.0 and result["a3"] == 0.0  # ratio 2 > 1.25**3


def test_stereo_prediction_clamped_gt_not() -> None:
    # GT disparity 1 px with f·B = 100 -> 100 m: kept (no GT mask). An exact prediction is clamped to 80 m.
    gt = torch.tensor([[1.0, 0.0]])
    pred = gt / 2  # fraction of width, W = 2
    metric = StereoMetrics(keep_per_image=True)
    metric.update(pred[None], [gt], focal=200.0, baseline=0.5)
    result = metric.compute()
    assert float(result["abs_rel"]) == pytest.approx(0.2)
    assert float(result["d1_all"]) == 0.0
    assert metric.per_image()[0]["index"] == 0


def test_gt_disparity_fed_back_is_perfect() -> None:
    gt = torch.rand(2, 6, 12) * 40 + 5
    gt[:, 0, :] = 0.0  # invalid row
    metric = StereoMetrics()
    metric.update(gt / 12, list(gt), focal=[720.0, 700.0], baseline=MD1_STEREO_BASELINE)
    result = metric.compute()
    assert float(result["d1_all"]) == 0.0
    assert float(result["abs_rel"]) == pytest.approx(0.0, abs=1e-6)
    assert metric.counts() == {"num_images": 2, "num_skipped": 0}


# Real KITTI raw calibration per date: image size and P_rect_02 (§1.1 of the reference). The KITTI 2015
# images come from these dates, and their per-image calib files carry the same P_rect_02.
KITTI_DATES = {
    "2011_09_26": ((375, 1242), 721.5377),
    "2011_09_28": ((370, 1224), 707.0493),
    "2011_09_29": ((374, 1238), 718.3351),
    "2011_10_03": ((376, 1241), 718.856),
}


@pytest.mark.parametrize("date", list(KITTI_DATES))
def test_width_to_focal_table_equals_the_calibration_focal(tmp_path: Path, date: str) -> None:
    """monodepth's width->focal table and the calibration (which we use) agree on real KITTI widths."""
    (height, width), focal = KITTI_DATES[date]
    calib = tmp_path / "calib_cam_to_cam.txt"
    calib.write_text(
        f"S_rect_02: {width}.0 {height}.0\nR_rect_00: 1 0 0 0 1 0 0 0 1\n"
        f"P_rect_02: {focal:e} 0 600 4.485728e+01 0 {focal:e} 170 0 0 0 1 0\n"
        f"P_rect_03: {focal:e} 0 600 -3.395242e+02 0 {focal:e} 170 0 0 0 1 0\n"
    )
    loaded = load_cam_to_cam_calib(calib)
    assert loaded.image_size == (height, width)
    assert WIDTH_TO_FOCAL[width] == loaded.focal
    if date == "2011_09_26":
        # The calibration baseline on the Eigen path, vs monodepth's fixed 0.54 m here.
        assert loaded.baseline == pytest.approx((339.5242 + 44.85728) / 721.5377)
        assert loaded.baseline == pytest.approx(0.5327, abs=1e-4)

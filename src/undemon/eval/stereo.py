"""Stereo evaluation against ground-truth disparity: the KITTI 2015 split and your own stereo folder.

KITTI 2015 stereo split (200 ``training`` images, ``disp_noc_0`` GT; :class:`StereoMetrics`), MD1
protocol (``docs/evaluation_protocol.md`` §2): the predicted left disparity (fraction of width, model
resolution) is resized bilinearly to the GT size and multiplied by the GT width; valid pixels are
``gt_disp > 0`` (no depth mask); depth = ``f·B / disparity`` for both prediction and GT; the predicted
depth is clamped to ``[1e-3, 80]``, the GT depth is not (GT beyond 80 m stays). Every number is computed
per image and averaged over images.

A stereo folder with ``disp/`` (:class:`DisparityMetrics`): the same prediction in pixels at GT
resolution, compared in pixels (no calibration involved): end-point error, bad-1/2/3 px and the same D1.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from undemon.config import MD1_STEREO_BASELINE
from undemon.eval.metrics import PerImageMetric, as_image_list, error_vector
from undemon.inference import resize_disparity
from undemon.report import DISPARITY_METRIC_NAMES, STEREO_METRIC_NAMES

#: monodepth's focal length (px) per KITTI image width, used by its KITTI-2015 path. Each is the
#: ``P_rect_02[0, 0]`` of the raw dates with that width (1242: 2011_09_26, 1241: 2011_10_03,
#: 1224: 2011_09_28, 1238: 2011_09_29), so the per-image calibration gives the same focal on real KITTI;
#: we read the calibration, which also works for other cameras (and the synthetic world).
WIDTH_TO_FOCAL: dict[int, float] = {1242: 721.5377, 1241: 718.856, 1224: 707.0493, 1238: 718.3351}


def _bad_pixels(gt_disp_px: Tensor, pred_disp_px: Tensor) -> tuple[Tensor, Tensor]:
    """``(bad, valid)`` masks ``[H, W]``: valid = gt > 0; bad = valid, error ≥ 3 px and ≥ 5 % of the GT."""
    valid = gt_disp_px > 0
    error = (gt_disp_px - pred_disp_px).abs()
    relative = error / torch.where(valid, gt_disp_px, torch.ones_like(gt_disp_px))
    # MD1's tests, ">=" on both (the KITTI devkit uses ">"); the ratio form (not error >= 0.05·gt) keeps
    # its rounding at the 5 % boundary.
    bad = valid & (error >= 3.0) & (relative >= 0.05)
    return bad, valid


def predicted_disparity_px(pred_disp: Tensor, gt_shape: tuple[int, int], dtype: torch.dtype) -> Tensor:
    """``[H, W]`` predicted disparity in pixels at GT resolution from ``[h, w]`` (fraction of the width,
    model resolution): bilinear resize, times the GT width."""
    return resize_disparity(pred_disp.to(dtype), gt_shape) * gt_shape[1]


def d1_all(gt_disp_px: Tensor, pred_disp_px: Tensor) -> float:
    """Percentage of bad pixels of one image, KITTI's D1-all as MD1 computes it.

    Args:
        gt_disp_px: ``[H, W]`` ground-truth disparity in pixels, 0 = invalid.
        pred_disp_px: ``[H, W]`` predicted disparity in pixels at the same resolution.

    A pixel is bad when ``|gt - pred| >= 3`` px **and** ``|gt - pred| / gt >= 0.05``; the result is
    ``100 · #bad / #valid``. Raises ValueError when no pixel is valid.
    """
    if gt_disp_px.shape != pred_disp_px.shape:
        raise ValueError(f"shapes differ: {tuple(gt_disp_px.shape)} vs {tuple(pred_disp_px.shape)}")
    bad, valid = _bad_pixels(gt_disp_px, pred_disp_px)
    num_valid = int(valid.sum())
    if num_valid == 0:
        raise ValueError("no valid ground-truth disparity (all zero)")
    return 100.0 * int(bad.sum()) / num_valid


def _per_image(values: Sequence[float] | Tensor | float, count: int, name: str) -> list[float]:
    if isinstance(values, (int, float)):
        return [float(values)] * count
    out = [float(v) for v in (values.flatten().tolist() if isinstance(values, Tensor) else values)]
    if len(out) != count:
        raise ValueError(f"{name}: {len(out)} values for {count} images")
    return out


class StereoMetrics(PerImageMetric):
    """Per-image D1-all and depth errors on the KITTI 2015 stereo split, averaged over images.

    ``update`` takes the raw predicted left disparities (fraction of width, model resolution) and the GT
    disparities in pixels at native resolution, with each image's focal length (px, from its calibration:
    equal to :data:`WIDTH_TO_FOCAL` on real KITTI) and baseline (MD1 uses :data:`MD1_STEREO_BASELINE`).
    Focal and baseline scale both depths alike: they leave D1-all, abs rel, log RMSE and the δ-accuracies
    unchanged, and set the metres of RMSE / sq rel and which depths the 80 m clamp hits.

    Images without a valid GT pixel are skipped and counted, see :class:`PerImageMetric`.
    """

    names = STEREO_METRIC_NAMES

    def __init__(
        self, min_depth: float = 1e-3, max_depth: float = 80.0, keep_per_image: bool = False
    ) -> None:
        super().__init__(keep_per_image)
        if not 0 < min_depth < max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
        self.min_depth = min_depth
        self.max_depth = max_depth

    def image_errors(
        self, pred_disp: Tensor, gt_disp_px: Tensor, focal: float, baseline: float
    ) -> Tensor | None:
        """``[8]`` float64 in :data:`STEREO_METRIC_NAMES` order for one image, None without valid GT.

        Args:
            pred_disp: ``[h, w]`` predicted left disparity, fraction of width, model resolution.
            gt_disp_px: ``[H, W]`` GT disparity in px, 0 = invalid.
            focal: px at GT resolution; baseline: metres.
        """
        pred_px = predicted_disparity_px(pred_disp, tuple(gt_disp_px.shape), gt_disp_px.dtype)
        bad, valid = _bad_pixels(gt_disp_px, pred_px)
        num_valid = int(valid.sum())
        if num_valid == 0:
            return None
        gt_depth = focal * baseline / gt_disp_px[valid].double()
        # A zero predicted disparity gives inf, which the clamp turns into max_depth (MD1's KITTI path).
        pred_depth = (focal * baseline / pred_px[valid].double()).clamp(self.min_depth, self.max_depth)
        errors = error_vector(gt_depth, pred_depth)
        d1 = errors.new_tensor([100.0 * int(bad.sum()) / num_valid])
        return torch.cat([errors[:4], d1, errors[4:]])

    def update(
        self,
        pred_disp: Sequence[Tensor] | Tensor,
        gt_disp_px: Sequence[Tensor] | Tensor,
        focal: Sequence[float] | Tensor | float,
        baseline: Sequence[float] | Tensor | float = MD1_STEREO_BASELINE,
        index: Sequence[int] | Tensor | None = None,
    ) -> None:
        """Add a batch.

        Args:
            pred_disp: ``[B, h, w]`` or a list of ``[h, w]`` (fraction of width, model resolution).
            gt_disp_px: list of ``[H_i, W_i]`` GT disparities in px (0 = invalid).
            focal, baseline: per image (``[B]``) or one value for all.
            index: split positions (default: the running local count).
        """
        preds = as_image_list(pred_disp, "pred_disp")
        gts = as_image_list(gt_disp_px, "gt_disp_px")
        if len(preds) != len(gts):
            raise ValueError(f"{len(preds)} predictions for {len(gts)} ground-truth maps")
        focals = _per_image(focal, len(preds), "focal")
        baselines = _per_image(baseline, len(preds), "baseline")
        errors = [
            self.image_errors(p, g, f, b) for p, g, f, b in zip(preds, gts, focals, baselines, strict=True)
        ]
        self.add_images(errors, index)


#: The pixel thresholds of the bad-k percentages (Middlebury: error strictly above k px).
BAD_THRESHOLDS_PX: tuple[float, ...] = (1.0, 2.0, 3.0)


class DisparityMetrics(PerImageMetric):
    """Per-image disparity errors in pixels (:data:`DISPARITY_METRIC_NAMES`), averaged over images.

    For a stereo folder with ground truth (``disp/``): the predicted left disparity (fraction of width,
    model resolution) is resized bilinearly to the GT size and multiplied by the GT width, as for
    :class:`StereoMetrics`; valid pixels are ``gt > 0`` (0 = unknown). Per image: ``epe`` = mean
    ``|gt - pred|`` (px), ``bad1``/``bad2``/``bad3`` = percentage of valid pixels with ``|gt - pred| > k``
    (Middlebury's bad-k), ``d1_all`` = KITTI's D1 (error >= 3 px and >= 5 %, :func:`d1_all`'s test).

    Images without a valid GT pixel are skipped and counted, see :class:`PerImageMetric`.
    """

    names = DISPARITY_METRIC_NAMES

    def image_errors(self, pred_disp: Tensor, gt_disp_px: Tensor) -> Tensor | None:
        """``[5]`` float64 in :data:`DISPARITY_METRIC_NAMES` order for one image, None without valid GT.

        Args:
            pred_disp: ``[h, w]`` predicted left disparity, fraction of width, model resolution.
            gt_disp_px: ``[H, W]`` GT disparity in px, 0 = unknown.
        """
        gt = gt_disp_px.double()
        pred_px = predicted_disparity_px(pred_disp, tuple(gt.shape), gt.dtype)
        bad, valid = _bad_pixels(gt, pred_px)
        num_valid = int(valid.sum())
        if num_valid == 0:
            return None
        error = (gt - pred_px)[valid].abs()
        bads = [100.0 * float((error > k).double().mean()) for k in BAD_THRESHOLDS_PX]
        d1 = 100.0 * int(bad.sum()) / num_valid
        return torch.tensor([float(error.mean()), *bads, d1], dtype=torch.float64)

    def update(
        self,
        pred_disp: Sequence[Tensor] | Tensor,
        gt_disp_px: Sequence[Tensor] | Tensor,
        index: Sequence[int] | Tensor | None = None,
    ) -> None:
        """Add a batch: ``pred_disp`` ``[B, h, w]`` or a list of ``[h, w]`` (fraction of width, model
        resolution), ``gt_disp_px`` a list of ``[H_i, W_i]`` GT disparities in px (0 = unknown);
        ``index`` = split positions (default: the running local count)."""
        preds = as_image_list(pred_disp, "pred_disp")
        gts = as_image_list(gt_disp_px, "gt_disp_px")
        if len(preds) != len(gts):
            raise ValueError(f"{len(preds)} predictions for {len(gts)} ground-truth maps")
        self.add_images([self.image_errors(p, g) for p, g in zip(preds, gts, strict=True)], index)

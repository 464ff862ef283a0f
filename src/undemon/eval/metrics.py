"""Depth metrics of the Eigen-split protocol: crops, the seven errors, per-image averaging (torchmetrics).

Follows the monodepth (MD1) protocol that UnDEMoN's published numbers use, see
``docs/evaluation_protocol.md`` §1 (section numbers below refer to it); ground truth comes from
:mod:`undemon.kitti.lidar`, predictions are turned into depth by :mod:`undemon.inference`:

1. the left disparity (fraction of width, model resolution) is resized bilinearly to the GT size and
   multiplied by the GT width, then turned into depth with the calibration's focal and baseline (§1.4-1.5);
2. the whole predicted depth map is clamped to [min_depth, max_depth] (§1.3);
3. valid pixels = gt > min_depth, gt < max_depth, inside the Garg crop of *that image's own size* (§1.2);
4. the seven errors are computed per image and averaged over images, not pooled over pixels (§1.7).

Per-image median scaling (monodepth2/SfMLearner, for monocular models) is an option, off by default.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from undemon.report import DEPTH_METRIC_NAMES

# (top, bottom, left, right) as fractions of (H, H, W, W) (§1.2). The constants are the reference's own
# float literals: recomputing "nicer" fractions changes the truncated boxes (e.g. 366 vs 367 rows).
_CROP_FRACTIONS: dict[str, tuple[float, float, float, float]] = {
    "garg": (0.40810811, 0.99189189, 0.03594771, 0.96405229),
    "eigen": (0.3324324, 0.91351351, 0.0359477, 0.96405229),
}
CROPS: tuple[str, ...] = ("garg", "eigen", "none")


class DepthProtocol(Protocol):
    """The switches of a depth protocol (:class:`undemon.config.DepthProtocolConfig`, which imports this
    module, hence a structural type)."""

    crop: str
    min_depth: float
    max_depth: float
    median_scaling: bool
    post_process: bool


def describe_depth_protocol(protocol: DepthProtocol, gt_source: str) -> str:
    """The depth protocol in words, as table titles state it: crop, cap, ground truth, scaling, e.g.
    ``garg crop, depth 0.001-80 m, GT lidar_x, calibrated scale``."""
    scaling = "median scaling" if protocol.median_scaling else "calibrated scale"
    return (
        f"{protocol.crop} crop, depth {protocol.min_depth:g}-{protocol.max_depth:g} m, GT {gt_source}, "
        f"{scaling}{flip_text(protocol.post_process)}"
    )


def flip_text(post_process: bool) -> str:
    """How the disparity was predicted, as a protocol's description ends."""
    return ", flip post-processing" if post_process else ""


# --------------------------------------------------------------------------------------------------
# Crops and errors
# --------------------------------------------------------------------------------------------------


def crop_box(height: int, width: int, crop: str) -> tuple[int, int, int, int]:
    """Evaluation crop ``(top, bottom, left, right)``: rows ``[top, bottom)``, columns ``[left, right)``.

    The fractions are multiplied by the image's own size and truncated towards zero, as the reference's
    ``astype(np.int32)`` does. ``crop="none"`` is the whole image.
    """
    if crop == "none":
        return 0, height, 0, width
    if crop not in _CROP_FRACTIONS:
        raise ValueError(f"crop must be one of {CROPS}, got {crop!r}")
    top, bottom, left, right = _CROP_FRACTIONS[crop]
    return int(top * height), int(bottom * height), int(left * width), int(right * width)


def crop_mask(height: int, width: int, crop: str, device: torch.device | None = None) -> Tensor:
    """Boolean mask ``[H, W]``, True inside :func:`crop_box`."""
    top, bottom, left, right = crop_box(height, width, crop)
    mask = torch.zeros(height, width, dtype=torch.bool, device=device)
    mask[top:bottom, left:right] = True
    return mask


def error_vector(gt: Tensor, pred: Tensor) -> Tensor:
    """The seven errors of :data:`DEPTH_METRIC_NAMES` as one float64 vector ``[7]``; ``gt, pred: [N] > 0``."""
    gt = gt.double()
    pred = pred.double()
    thresh = torch.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return torch.stack(
        [
            (diff.abs() / gt).mean(),
            (diff**2 / gt).mean(),
            (diff**2).mean().sqrt(),
            ((gt.log() - pred.log()) ** 2).mean().sqrt(),
            (thresh < 1.25).double().mean(),
            (thresh < 1.25**2).double().mean(),
            (thresh < 1.25**3).double().mean(),
        ]
    )


def compute_depth_errors(gt: Tensor, pred: Tensor) -> dict[str, Tensor]:
    """Depth errors of one image (§1.7) on its valid pixels.

    Args:
        gt: ``[N]`` ground-truth depths in metres, all > 0.
        pred: ``[N]`` predicted depths in metres, all > 0.

    Returns:
        ``abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3`` as 0-d float64 tensors (natural log; ``a_k`` is the
        fraction of pixels with ``max(gt/pred, pred/gt) < 1.25**k``).
    """
    if gt.shape != pred.shape or gt.dim() != 1 or gt.numel() == 0:
        raise ValueError(f"expected two non-empty [N] tensors, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    return dict(zip(DEPTH_METRIC_NAMES, error_vector(gt, pred).unbind(), strict=True))


# --------------------------------------------------------------------------------------------------
# The metric
# --------------------------------------------------------------------------------------------------


def as_image_list(maps: Sequence[Tensor] | Tensor, name: str) -> list[Tensor]:
    """A batch ``[B, H, W]`` or a list of ``[H_i, W_i]`` maps as a list of ``[H_i, W_i]`` maps."""
    if isinstance(maps, Tensor):
        if maps.dim() != 3:
            raise ValueError(f"{name}: expected [B, H, W] or a list of [H, W], got shape {tuple(maps.shape)}")
        return list(maps.unbind(0))
    return list(maps)


class PerImageMetric(Metric):
    """Base of the metrics that average per-image values over images (the reference protocols).

    Subclasses name their values in :attr:`names` and call :meth:`add_images` with one ``[len(names)]``
    float64 vector per image, or None for an image without a valid pixel: such an image has no defined
    error, so it is left out of the means but counted (:meth:`counts`) and given NaN in :meth:`per_image`.

    States are sums reduced with ``sum`` and per-image rows with ``cat``, so a DDP result equals the
    single-process one.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False
    names: tuple[str, ...] = ()

    sums: Tensor
    num_images: Tensor
    num_skipped: Tensor
    row_index: list[Tensor]
    row_values: list[Tensor]

    def __init__(self, keep_per_image: bool = False) -> None:
        super().__init__()
        self.keep_per_image = keep_per_image
        # float64 sums: hundreds of per-image means must add up without drift to match numpy references.
        self.add_state("sums", torch.zeros(len(self.names), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("num_images", torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        self.add_state("num_skipped", torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        if keep_per_image:
            self.add_state("row_index", [], dist_reduce_fx="cat")
            self.add_state("row_values", [], dist_reduce_fx="cat")

    def add_images(self, errors: Sequence[Tensor | None], index: Sequence[int] | Tensor | None) -> None:
        """Accumulate per-image vectors; ``index`` = split positions, default the running local count."""
        if index is None:
            start = int(self.num_images + self.num_skipped)
            index = range(start, start + len(errors))
        indices = [int(i) for i in index]
        if len(indices) != len(errors):
            raise ValueError(f"{len(indices)} indices for {len(errors)} images")
        for vector in errors:
            if vector is None:
                self.num_skipped += 1
            else:
                self.sums += vector.to(self.sums.device)
                self.num_images += 1
        if self.keep_per_image and errors:
            nan = torch.full((len(self.names),), float("nan"), dtype=torch.float64)
            rows = [nan if vector is None else vector.cpu() for vector in errors]
            self.row_index.append(torch.tensor(indices, dtype=torch.int64, device=self.sums.device))
            self.row_values.append(torch.stack(rows).to(self.sums.device))

    def compute(self) -> dict[str, Tensor]:
        """Mean over the evaluated images of each per-image value (NaN when none was evaluated)."""
        return dict(zip(self.names, (self.sums / self.num_images).unbind(), strict=True))

    def counts(self) -> dict[str, int]:
        """``{"num_images": evaluated, "num_skipped": without any valid pixel}`` over all processes."""
        with self.sync_context():
            return {"num_images": int(self.num_images), "num_skipped": int(self.num_skipped)}

    def per_image(self) -> list[dict[str, float | int]]:
        """One row per image, sorted by split index: ``{"index": i, <name>: value, …}`` (NaN if skipped)."""
        if not self.keep_per_image:
            raise RuntimeError(f"{type(self).__name__}(keep_per_image=True) is needed for per-image rows")
        with self.sync_context():
            # A list of batches locally, one concatenated tensor after a DDP sync.
            if isinstance(self.row_index, list) and not self.row_index:
                return []
            index = dim_zero_cat(self.row_index).cpu()
            values = dim_zero_cat(self.row_values).cpu()
        return [
            {"index": int(index[i]), **dict(zip(self.names, values[i].tolist(), strict=True))}
            for i in torch.argsort(index).tolist()
        ]


class DepthMetrics(PerImageMetric):
    """Per-image depth errors averaged over images (the Eigen-split numbers of the paper's Table 1).

    ``update`` takes predicted and ground-truth depth maps at GT resolution (use
    :func:`undemon.inference.disparity_to_depth_at_gt` first). Per image, in MD1's order: the predicted
    depth is clamped to ``[min_depth, max_depth]``; valid pixels are ``min_depth < gt < max_depth`` inside
    the crop; the seven errors are computed on them. ``max_depth=50`` gives the "cap 50 m" rows: both the
    GT mask and the clamp move (§1.3).

    With ``median_scaling`` (monocular models; never for UnDEMoN) each image's masked prediction is first
    multiplied by ``median(gt) / median(pred)`` and clamped afterwards, monodepth2's order.

    Images without a valid pixel are skipped and counted, see :class:`PerImageMetric`.
    """

    names = DEPTH_METRIC_NAMES

    def __init__(
        self,
        crop: str = "garg",
        min_depth: float = 1e-3,
        max_depth: float = 80.0,
        median_scaling: bool = False,
        keep_per_image: bool = False,
    ) -> None:
        super().__init__(keep_per_image)
        if crop not in CROPS:
            raise ValueError(f"crop must be one of {CROPS}, got {crop!r}")
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth} and {max_depth}")
        self.crop = crop
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.median_scaling = median_scaling

    @classmethod
    def of(cls, protocol: DepthProtocol, keep_per_image: bool = False) -> DepthMetrics:
        """The metric of a depth protocol (its crop, caps and scaling; the ``eval`` keys)."""
        return cls(
            protocol.crop, protocol.min_depth, protocol.max_depth, protocol.median_scaling, keep_per_image
        )

    def image_errors(self, pred_depth: Tensor, gt_depth: Tensor) -> Tensor | None:
        """Errors ``[7]`` (float64) of one image ``[H, W]`` under this metric's settings; None if no pixel
        is valid."""
        if pred_depth.shape != gt_depth.shape:
            raise ValueError(
                f"prediction {tuple(pred_depth.shape)} and ground truth {tuple(gt_depth.shape)}"
                " differ in size"
            )
        # Slicing the crop box first selects the same pixels in the same row-major order as a full-size
        # crop mask would, while touching only the box (~54 % of the pixels for the Garg crop).
        top, bottom, left, right = crop_box(gt_depth.shape[0], gt_depth.shape[1], self.crop)
        gt_box = gt_depth[top:bottom, left:right]
        mask = (gt_box > self.min_depth) & (gt_box < self.max_depth)
        if not bool(mask.any()):
            return None
        gt = gt_box[mask].double()
        pred = pred_depth[top:bottom, left:right][mask].double()
        if self.median_scaling:
            # torch.quantile interpolates like np.median (torch.median returns the lower middle value).
            pred = pred * (torch.quantile(gt, 0.5) / torch.quantile(pred, 0.5))
        # Clamping the selected pixels equals MD1's clamp of the whole map before masking.
        return error_vector(gt, pred.clamp(self.min_depth, self.max_depth))

    def update(
        self,
        pred_depth: Sequence[Tensor] | Tensor,
        gt_depth: Sequence[Tensor] | Tensor,
        index: Sequence[int] | Tensor | None = None,
    ) -> None:
        """Add a batch.

        Args:
            pred_depth: ``[B, H, W]`` or a list of ``[H_i, W_i]`` predicted depths (metres) at GT resolution.
            gt_depth: the same shapes, ground-truth depth, 0 where there is none.
            index: position of each image in its split (for :meth:`per_image`); by default the running
                count of images this process has seen.
        """
        preds = as_image_list(pred_depth, "pred_depth")
        gts = as_image_list(gt_depth, "gt_depth")
        if len(preds) != len(gts):
            raise ValueError(f"{len(preds)} predictions for {len(gts)} ground-truth maps")
        self.add_images([self.image_errors(p, g) for p, g in zip(preds, gts, strict=True)], index)

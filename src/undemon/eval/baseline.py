"""The paper's "train set mean" baseline (Table 1, first row): the per-pixel mean of the training ground
truth, resized to each test image and scored with the same :class:`~undemon.eval.metrics.DepthMetrics`
as the model.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol

import torch
import torch.nn.functional as F
from torch import Tensor

from undemon.config import DepthProtocolConfig
from undemon.errors import ConfigError
from undemon.eval.metrics import DepthMetrics


class DepthSplit(Protocol):
    """What the baseline needs of a dataset: its length and each sample's GT depth without the images."""

    def __len__(self) -> int: ...

    def gt_depth(self, index: int) -> Tensor | None: ...


def train_set_mean_depth(
    gt_depths: Iterable[Tensor], min_depth: float = 1e-3, max_depth: float = 80.0
) -> Tensor:
    """Per-pixel mean ``[H, W]`` of the valid training ground truth (the paper's "train set mean" row).

    Args:
        gt_depths: training GT maps ``[H, W]``, all the same size (0 = none).
        min_depth, max_depth: a pixel counts where ``min_depth < gt < max_depth``, as in evaluation.

    Pixels never valid (sparse LiDAR leaves holes, sky has none) get the mean of all valid values, so the
    baseline predicts a finite depth everywhere. Evaluate it on other sizes with :func:`resize_mean_depth`.
    """
    total: Tensor | None = None
    count: Tensor | None = None
    for gt in gt_depths:
        gt = gt.double()
        valid = (gt > min_depth) & (gt < max_depth)
        if total is None or count is None:
            total = torch.zeros_like(gt)
            count = torch.zeros_like(gt)
        elif gt.shape != total.shape:
            raise ValueError(
                f"all ground-truth maps must share one size, got {tuple(gt.shape)} and {tuple(total.shape)}"
            )
        total += torch.where(valid, gt, torch.zeros_like(gt))
        count += valid.double()
    if total is None or count is None or not bool((count > 0).any()):
        raise ValueError("no valid ground-truth pixel to average")
    global_mean = total.sum() / count.sum()
    return torch.where(count > 0, total / count.clamp(min=1), global_mean).float()


def resize_mean_depth(mean_depth: Tensor, gt_shape: tuple[int, int]) -> Tensor:
    """The baseline map ``[h, w]`` resized bilinearly (``align_corners=False``) to ``gt_shape = (H, W)``."""
    return F.interpolate(mean_depth[None, None], size=gt_shape, mode="bilinear", align_corners=False)[0, 0]


def gt_depth_maps(dataset: DepthSplit, split_key: str, max_images: int | None = None) -> list[Tensor]:
    """Ground-truth depth maps ``[H_i, W_i]`` of a split (at most ``max_images``, evenly spaced).

    Raises:
        ConfigError: (naming ``split_key``) the split has no ground-truth depth.
    """
    indices: Sequence[int] = range(len(dataset))
    if max_images is not None and len(dataset) > max_images:
        step = len(dataset) / max_images
        indices = [int(i * step) for i in range(max_images)]
    maps = []
    for i in indices:
        gt = dataset.gt_depth(i)
        if gt is None:
            raise ConfigError(split_key, "the split has no ground-truth depth for the baseline")
        maps.append(gt)
    return maps


def train_set_mean_baseline(
    train: DepthSplit, test: DepthSplit, protocol: DepthProtocolConfig, max_train_images: int | None = 2000
) -> dict[str, float]:
    """The "train set mean" row: the per-pixel mean of the training ground truth, resized to each test
    image, scored with the same :class:`DepthMetrics` as the model.

    Training maps of another size than the first are resized (nearest) to it, which keeps sparse LiDAR
    samples unblurred; at most ``max_train_images`` evenly spaced training images are averaged.
    """
    train_maps = gt_depth_maps(train, "data.train_split", max_train_images)
    shape = tuple(train_maps[0].shape[-2:])
    same = [
        m if tuple(m.shape[-2:]) == shape else F.interpolate(m[None, None], size=shape, mode="nearest")[0, 0]
        for m in train_maps
    ]
    mean = train_set_mean_depth(same, protocol.min_depth, protocol.max_depth)
    metric = DepthMetrics.of(protocol)
    test_maps = gt_depth_maps(test, "data.test_split")
    metric.update([resize_mean_depth(mean, tuple(gt.shape[-2:])) for gt in test_maps], test_maps)
    return {k: float(v) for k, v in metric.compute().items()}

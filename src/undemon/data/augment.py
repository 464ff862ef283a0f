"""Training augmentation of UnDEMoN 2.0, batched on tensors so it runs wherever the batch lives.

The paper: "flipping and cropping with a random probability of 0.5 and color augmentations, such as,
random brightness, random gamma and randomly shifting colors in the ranges of [0.5,2.0], [0.8,1.2],
[0.8,1.2]"; the colour part follows monodepth (applied with p = 0.5, the same draw for both views, then
clipped to [0, 1]). Every image of a sample (left, right, temporal sources) gets the same draw, so the
stereo and temporal geometry of the sample is preserved; samples of a batch get independent draws.

Applied in this order, each on the samples its coin selects:

1. **Swap-flip** (``flip_p``): ``left' = fliplr(right)``, ``right' = fliplr(left)``,
   ``sources' = fliplr(sources_right)``, ``sources_right' = fliplr(sources)``. Mirroring the world
   (``X -> -X``) turns the right camera into a left camera at ``-X`` of the other one, so the pair keeps
   "right camera at +baseline" and positive disparities. A mirrored column is ``x' = W - 1 - x`` (pixel
   centres at integers), so ``cx' = W - 1 - cx``; ``fx`` keeps its sign because the world is mirrored
   too. This assumes both rectified cameras share ``K`` (true for KITTI's ``P_rect_02``/``P_rect_03``).
2. **Crop** (``crop_p``): an integer box ``(x0, y0, cw, ch)`` with ``cw = round(s·W)``, ``ch = round(s·H)``,
   ``s ~ U(crop_scale)`` (aspect kept, so ``fx/fy`` stay consistent), resized back to ``(H, W)`` bilinearly
   with ``align_corners=False``. Output pixel ``u`` samples box column ``x0 + (u + 0.5)·cw/W - 0.5``,
   hence ``fx' = fx·W/cw`` and ``cx' = (cx - x0 + 0.5)·W/cw - 0.5`` (same for y with ``H/ch``).
3. **Colour** (``color_p``): ``clip(img^γ · b · c_k, 0, 1)`` with ``γ ~ U(gamma)``, ``b ~ U(brightness)``,
   ``c_k ~ U(color)`` per RGB channel.

Randomness: :meth:`Augmenter.sample_params` draws every number on the CPU from the given
``torch.Generator`` (or the global RNG, which ``seed_everything`` seeds), always the same count per
batch, so a seed fixes the augmentation on any device.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from undemon.config import AugmentConfig

#: Batch keys holding images of the sample (``B,3,H,W`` or ``B,S,3,H,W``).
IMAGE_KEYS = ("left", "right", "sources", "sources_right")
#: Keys the augmenter cannot transform consistently (their geometry would no longer match the images).
_GT_KEYS = ("gt_depth", "gt_disp", "gt_poses")


@dataclass
class AugmentParams:
    """One batch's draws (CPU tensors, ``B`` = batch size).

    ``flip``, ``crop``, ``color``: ``B`` bool, which samples get each step; ``box``: ``B,4`` int64
    ``(x0, y0, cw, ch)`` crop boxes in pixels; ``gamma``, ``brightness``: ``B``; ``color_scale``: ``B,3``.
    """

    flip: Tensor
    crop: Tensor
    box: Tensor
    color: Tensor
    gamma: Tensor
    brightness: Tensor
    color_scale: Tensor


def _uniform(
    bounds: tuple[float, float], shape: tuple[int, ...], generator: torch.Generator | None
) -> Tensor:
    lo, hi = bounds
    return lo + (hi - lo) * torch.rand(shape, generator=generator, dtype=torch.float64)


class Augmenter(nn.Module):
    """Paper augmentation of a training batch (see the module docstring for the maths).

    ``forward(batch)`` takes the dataset batch (``left``, ``right``: ``B,3,H,W``; optional ``sources``,
    ``sources_right``: ``B,S,3,H,W``; ``K``: ``B,3,3``) and returns a new dict with those keys
    transformed and every other key passed through. It has no parameters; being a Module lets it sit on
    the LightningModule / DataModule and follow the device of the batch.
    """

    def __init__(self, config: AugmentConfig | None = None) -> None:
        super().__init__()
        self.config = config or AugmentConfig()
        self.config.validate()

    def sample_params(
        self, batch_size: int, height: int, width: int, generator: torch.Generator | None = None
    ) -> AugmentParams:
        """Draw the augmentation of ``batch_size`` samples of size ``(height, width)``.

        The same number of values is drawn whatever the probabilities, so the RNG stream (and hence the
        next batches) does not depend on which steps happened to fire.
        """
        cfg, b = self.config, batch_size
        flip = torch.rand(b, generator=generator) < cfg.flip_p
        crop = torch.rand(b, generator=generator) < cfg.crop_p
        scale = _uniform(cfg.crop_scale, (b,), generator)
        ch = (scale * height).round().long().clamp(1, height)
        cw = (scale * width).round().long().clamp(1, width)
        # floor(u·(n+1)) is uniform over the n+1 valid integer offsets 0…n (u < 1 keeps it <= n).
        y0 = (torch.rand(b, generator=generator, dtype=torch.float64) * (height - ch + 1)).floor().long()
        x0 = (torch.rand(b, generator=generator, dtype=torch.float64) * (width - cw + 1)).floor().long()
        color = torch.rand(b, generator=generator) < cfg.color_p
        return AugmentParams(
            flip=flip,
            crop=crop,
            box=torch.stack([x0, y0, cw, ch], dim=1),
            color=color,
            gamma=_uniform(cfg.gamma, (b,), generator).float(),
            brightness=_uniform(cfg.brightness, (b,), generator).float(),
            color_scale=_uniform(cfg.color, (b, 3), generator).float(),
        )

    def forward(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> dict[str, Any]:
        """Augment a batch with fresh draws (identity, as a shallow copy, when disabled)."""
        if not self.config.enabled:
            return dict(batch)
        height, width = batch["left"].shape[-2:]
        params = self.sample_params(batch["left"].shape[0], height, width, generator)
        return self.apply_params(batch, params)

    def apply_params(self, batch: dict[str, Any], params: AugmentParams) -> dict[str, Any]:
        """Apply given draws (deterministic). Shapes as in :meth:`forward`."""
        for key in _GT_KEYS:
            if key in batch:
                raise ValueError(f"batch has {key!r}: the augmenter is for training batches without GT")
        if ("sources" in batch) != ("sources_right" in batch):
            raise ValueError("'sources' and 'sources_right' must come together (the swap-flip needs both)")
        out = dict(batch)
        views, num_sources = _stack_views(batch)
        K = batch["K"].clone()
        device = views.device
        height, width = views.shape[-2:]

        flip = params.flip.to(device)
        if flip.any():
            # Reorder the views as (right, left, sources_right, sources), then mirror them.
            s = num_sources
            order = [1, 0, *range(2 + s, 2 + 2 * s), *range(2, 2 + s)]
            swapped = views[:, order].flip(-1)
            views = torch.where(flip[:, None, None, None, None], swapped, views)
            K[:, 0, 2] = torch.where(flip, (width - 1) - K[:, 0, 2], K[:, 0, 2])

        idx = params.crop.nonzero().squeeze(1).to(device)
        if idx.numel():
            box = params.box.to(device=device, dtype=views.dtype)[idx]
            views = views.clone()
            views[idx] = _crop_resize(views[idx], box)
            x0, y0, cw, ch = box.unbind(1)
            sx, sy = width / cw, height / ch
            # Output pixel u sees box column x0 + (u + 0.5)/sx - 0.5, so x -> (x - x0 + 0.5)·sx - 0.5.
            affine = torch.zeros(idx.numel(), 3, 3, dtype=K.dtype, device=device)
            affine[:, 0, 0] = sx
            affine[:, 0, 2] = (0.5 - x0) * sx - 0.5
            affine[:, 1, 1] = sy
            affine[:, 1, 2] = (0.5 - y0) * sy - 0.5
            affine[:, 2, 2] = 1.0
            K[idx] = affine @ K[idx]

        idx = params.color.nonzero().squeeze(1).to(device)
        if idx.numel():
            gamma = params.gamma.to(device=device, dtype=views.dtype)[idx].view(-1, 1, 1, 1, 1)
            bright = params.brightness.to(device=device, dtype=views.dtype)[idx].view(-1, 1, 1, 1, 1)
            scale = params.color_scale.to(device=device, dtype=views.dtype)[idx].view(-1, 1, 3, 1, 1)
            views = views.clone()
            views[idx] = (views[idx].pow(gamma) * bright * scale).clamp(0.0, 1.0)

        out["left"], out["right"] = views[:, 0], views[:, 1]
        if num_sources:
            out["sources"] = views[:, 2 : 2 + num_sources]
            out["sources_right"] = views[:, 2 + num_sources :]
        out["K"] = K
        return out


def _stack_views(batch: dict[str, Any]) -> tuple[Tensor, int]:
    """``B,V,3,H,W`` = (left, right, sources…, sources_right…) and the number of sources ``S``."""
    views = [batch["left"][:, None], batch["right"][:, None]]
    num_sources = 0
    if "sources" in batch:
        num_sources = batch["sources"].shape[1]
        views += [batch["sources"], batch["sources_right"]]
    return torch.cat(views, dim=1), num_sources


def _crop_resize(views: Tensor, box: Tensor) -> Tensor:
    """Crop each sample's box from all its views and resize back: ``n,V,3,H,W -> n,V,3,H,W``.

    ``box``: ``n,4`` ``(x0, y0, cw, ch)`` in pixels (float). With ``align_corners=False`` the normalised
    coordinate ``g`` covers pixel edges: ``e = (g + 1)·W/2``. Output edge ``e'`` maps to ``x0 + e'·cw/W``,
    i.e. ``g_src = (cw/W)·g_out + (2·x0 + cw)/W - 1``.
    """
    n, v, c, h, w = views.shape
    x0, y0, cw, ch = box.unbind(1)
    theta = torch.zeros(n, 2, 3, dtype=views.dtype, device=views.device)
    theta[:, 0, 0] = cw / w
    theta[:, 0, 2] = (2 * x0 + cw) / w - 1
    theta[:, 1, 1] = ch / h
    theta[:, 1, 2] = (2 * y0 + ch) / h - 1
    flat = views.reshape(n, v * c, h, w)
    grid = F.affine_grid(theta, [n, v * c, h, w], align_corners=False)
    out = F.grid_sample(flat, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out.reshape(n, v, c, h, w)

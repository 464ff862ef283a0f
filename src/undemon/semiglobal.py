"""Semi-global matching of a stereo pair over the training loss's appearance error (stereo-folder refinement).

DispNet, trained on a folder's pairs, predicts each pair's disparity at its training size from the left
image alone; where both views exist (``eval=stereo_folder``) the pair itself can do better. This module
matches the views directly: the cost of disparity ``d`` at a pixel is the appearance error the network
is trained with (:func:`undemon.losses.appearance_maps`: SSIM + L1 through the Charbonnier penalty) of the
left image against the right image shifted by ``d``, averaged over a small window; semi-global matching
(Hirschmüller's SGM, four scan directions) adds a penalty ``p1`` for a one-pixel change of disparity
between neighbours and ``p2`` for a larger jump, the discrete counterpart of the training's smoothness
term, and picks each pixel's best disparity with a sub-pixel parabola. The right view's disparities come
from matching the mirrored pair (the right image, mirrored, as the left); pixels whose two disparities
disagree (occluded in the other view) and the left strip whose match lies outside the right image take
the disparity of their nearest consistent neighbour on the far side (the background, as an occluded pixel
is), and DispNet's where a row has none.

Unlike a gradient step on the loss, the search considers every disparity of the range, so thin near
structures whose disparity lies far from the network's estimate are found.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from undemon.config import SemiglobalConfig
from undemon.geometry import warp_horizontal
from undemon.terms import Photometric

__all__ = ["aggregate", "background_fill", "consistent", "cost_volume", "semiglobal_disparity", "winner"]

#: Candidates whose warped images are built at once (memory ~ chunk·3·H·W floats).
_CHUNK = 16


def cost_volume(
    left: Tensor, right: Tensor, num_disparities: int, window: int, photometric: Photometric
) -> Tensor:
    """Appearance error of the left view against the right shifted by each integer disparity.

    Args:
        left, right: ``1,3,H,W`` rectified views in [0, 1].
        num_disparities: candidates ``0 … num_disparities - 1`` px.
        window: side of the box the per-pixel error is averaged over (odd; 1: none).
        photometric: the appearance error (its settings are ``model.loss``'s).

    Returns:
        ``D,H,W``: entry ``[d, y, x]`` = error of left pixel ``(x, y)`` against right pixel ``(x - d, y)``
        (the right image's zero padding beyond its left edge).
    """
    _, _, h, w = left.shape
    costs = []
    for start in range(0, num_disparities, _CHUNK):
        shifts = torch.arange(start, min(start + _CHUNK, num_disparities), dtype=left.dtype)
        n = len(shifts)
        shift = (-shifts / w).view(n, 1, 1, 1).expand(n, 1, h, w)
        estimate = warp_horizontal(right.expand(n, -1, -1, -1), shift)
        ssim, l1 = photometric.appearance(left.expand(n, -1, -1, -1), estimate)
        error = ssim.value + l1.value
        if window > 1:
            error = F.avg_pool2d(F.pad(error, (window // 2,) * 4, mode="replicate"), window, stride=1)
        costs.append(error[:, 0])
    return torch.cat(costs)


def _scan(cost: Tensor, p1: float, p2: float) -> Tensor:
    """SGM path costs along the last axis, left to right: ``D,N,L`` -> ``D,N,L``."""
    out = torch.empty_like(cost)
    prev = cost[..., 0]
    out[..., 0] = prev
    big = torch.finfo(cost.dtype).max / 4
    for i in range(1, cost.shape[-1]):
        floor = prev.min(dim=0, keepdim=True).values
        step = torch.minimum(
            F.pad(prev[1:], (0, 0, 0, 1), value=big), F.pad(prev[:-1], (0, 0, 1, 0), value=big)
        )
        best = torch.minimum(torch.minimum(prev, step + p1), floor + p2)
        prev = cost[..., i] + best - floor
        out[..., i] = prev
    return out


def aggregate(cost: Tensor, p1: float, p2: float) -> Tensor:
    """Semi-global aggregation of ``cost`` ``D,H,W`` over the four axis directions (the sum of their path
    costs; ``p1``: a ±1 px change between neighbours, ``p2``: any larger one, in cost units)."""
    rows = _scan(cost, p1, p2) + _scan(cost.flip(-1), p1, p2).flip(-1)
    columns = cost.transpose(1, 2)
    cols = _scan(columns, p1, p2) + _scan(columns.flip(-1), p1, p2).flip(-1)
    return rows + cols.transpose(1, 2)


def winner(cost: Tensor) -> Tensor:
    """``H,W`` disparity (px) of the lowest cost ``D,H,W``, refined by a parabola through its neighbours."""
    num = cost.shape[0]
    best = cost.argmin(dim=0)
    inner = best.clamp(1, num - 2)
    c0, c1, c2 = (cost.gather(0, i[None])[0] for i in (inner - 1, inner, inner + 1))
    offset = (0.5 * (c0 - c2) / (c0 - 2 * c1 + c2).clamp_min(1e-12)).clamp(-0.5, 0.5)
    return best.to(cost.dtype) + torch.where((best > 0) & (best < num - 1), offset, 0.0)


def consistent(disp_left: Tensor, disp_right: Tensor, tolerance: float = 1.0) -> Tensor:
    """``H,W`` bool: the left disparity (px) has its match inside the right image and the right view's
    disparity there agrees within ``tolerance`` px (the left-right check)."""
    w = disp_left.shape[-1]
    columns = torch.arange(w, dtype=disp_left.dtype).expand_as(disp_left)
    match = columns - disp_left
    seen = disp_right.gather(1, match.round().long().clamp(0, w - 1))
    return (match >= 0) & ((disp_left - seen).abs() <= tolerance)


def background_fill(disp: Tensor, valid: Tensor, fallback: Tensor) -> Tensor:
    """``disp`` ``H,W`` where ``valid``; elsewhere the smaller (farther) of the nearest valid disparities to
    the left and right in the row, or ``fallback`` where the row has none on either side."""
    h, w = disp.shape
    columns = torch.arange(w).expand(h, w)
    left_index = torch.cummax(torch.where(valid, columns, -1), dim=1).values
    right_index = torch.cummin(torch.where(valid, columns, w).flip(1), dim=1).values.flip(1)
    inf = torch.full_like(disp, float("inf"))
    left = torch.where(left_index >= 0, disp.gather(1, left_index.clamp_min(0)), inf)
    right = torch.where(right_index < w, disp.gather(1, right_index.clamp_max(w - 1)), inf)
    nearest = torch.minimum(left, right)
    return torch.where(valid, disp, torch.where(torch.isinf(nearest), fallback, nearest))


@torch.no_grad()
def semiglobal_disparity(
    left: Tensor, right: Tensor, fallback: Tensor, settings: SemiglobalConfig, photometric: Photometric
) -> Tensor:
    """The left view's disparity of a rectified pair by semi-global matching (module docstring).

    Args:
        left, right: ``1,3,H,W`` views in [0, 1] at the size to match at.
        fallback: ``h,w`` disparity (fraction of the width, any size; e.g. DispNet's) for the pixels no
            consistent neighbour covers.
        settings: the candidate range, window, penalties and left-right tolerance (``eval.semiglobal``;
            its ``scale`` is the caller's).
        photometric: the appearance error.

    Returns:
        ``H,W`` left disparity as a fraction of the width.
    """
    h, w = left.shape[-2:]
    num = max(2, round(settings.max_disp * w) + 1)

    def match(target: Tensor, source: Tensor) -> Tensor:
        cost = cost_volume(target, source, num, settings.window, photometric)
        return winner(aggregate(cost, settings.p1, settings.p2))

    disp_left = match(left, right)
    # The right view's disparity is the left disparity of the mirrored pair (right mirrored on the left).
    disp_right = match(right.flip(-1), left.flip(-1)).flip(-1)
    valid = consistent(disp_left, disp_right, settings.tolerance)
    resized = F.interpolate(
        fallback[None, None].to(left.dtype), size=(h, w), mode="bilinear", align_corners=False
    )
    return background_fill(disp_left, valid, resized[0, 0] * w) / w

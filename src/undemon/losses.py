"""Training losses of UnDEMoN 2.0, as pure functions on tensors.

Following UnDEMoN v1, photometric and smoothness maps are wrapped in the generalised Charbonnier
penalty ``ρ(x) = (x² + ε²)^α`` before averaging; ``ρ(0) = ε^(2α)`` (≈ 2e-3 for the defaults) is the
floor such a term reaches at a perfect match. The left-right consistency term is the paper's plain L1
(eq. for ``L_lr``), so a consistent disparity pair costs exactly 0.

Per-scale weighting is left to the caller: losses are computed at one scale, and `smoothness_weight`
gives the paper's ``λ_ds = 0.1/2^s``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from undemon.geometry import PaddingMode, warp_horizontal

__all__ = [
    "appearance_loss",
    "box_mean3x3",
    "charbonnier",
    "lr_consistency_loss",
    "smoothness_loss",
    "smoothness_weight",
    "ssim",
]

SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def charbonnier(x: Tensor, alpha: float = 0.45, eps: float = 1e-3) -> Tensor:
    """Generalised Charbonnier penalty ``ρ(x) = (x² + ε²)^α``, elementwise, no reduction.

    Even in ``x`` (so ``ρ(|x|) = ρ(x)``) and smooth at 0, unlike ``|x|``.
    """
    return (x * x + eps * eps) ** alpha


def _pad(x: Tensor, padding: Literal["valid", "reflect"]) -> Tensor:
    """No-op for ``"valid"``; 1-px reflection pad (``B,C,H+2,W+2``) for ``"reflect"``."""
    if padding == "reflect":
        return F.pad(x, (1, 1, 1, 1), mode="reflect")
    if padding == "valid":
        return x
    raise ValueError(f"padding must be 'valid' or 'reflect', got {padding!r}")


def box_mean3x3(x: Tensor) -> Tensor:
    """Mean over each 3x3 window, no padding: ``B,C,H,W`` -> ``B,C,H-2,W-2``.

    Equal to ``F.avg_pool2d(x, 3, stride=1)`` (to float rounding) but written as separable sums of
    shifted views: autograd's backward is then a few strided adds instead of ``avg_pool2d_backward``,
    and ``torch.compile`` fuses the whole SSIM into pointwise kernels (faster both eager and compiled;
    benchmarks/README.md has the figures).
    """
    rows = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    return (rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]) * (1.0 / 9.0)


def ssim(
    x: Tensor,
    y: Tensor,
    padding: Literal["valid", "reflect"] = "valid",
    window_mean: Callable[[Tensor], Tensor] = box_mean3x3,
) -> Tensor:
    """SSIM index map with a 3x3 box window (monodepth), not the loss.

    ``SSIM = (2μxμy + C1)(2σxy + C2) / ((μx² + μy² + C1)(σx² + σy² + C2))`` with local means over 3x3
    windows at stride 1 (`box_mean3x3`, monodepth's average pooling), ``σ² = E[x²] - μ²``,
    ``σxy = E[xy] - μxμy``, ``C1 = 0.01²``, ``C2 = 0.03²`` (images in [0, 1]).

    Args:
        x, y: ``B,C,H,W`` images.
        padding: ``"valid"`` (monodepth, UnDEMoN): no padding, map ``B,C,H-2,W-2``; map pixel ``(i, j)``
            is the window centred on image pixel ``(i+1, j+1)``. ``"reflect"`` (monodepth2): 1-px
            reflection padding, map ``B,C,H,W``.
        window_mean: the 3x3 window mean, ``B,C,H,W -> B,C,H-2,W-2`` (the benchmarks pass
            ``avg_pool2d`` to compare formulations).

    Returns:
        SSIM map, 1 where the windows are identical. In float32, ``E[x²] - μ²`` keeps ~1e-7 of
        rounding next to ``C2``, so near-constant windows are accurate to ~1e-4 only (as in monodepth).
    """
    x = _pad(x, padding)
    y = _pad(y, padding)
    mu_x, mu_y = window_mean(x), window_mean(y)
    var_x = window_mean(x * x) - mu_x * mu_x
    var_y = window_mean(y * y) - mu_y * mu_y
    cov_xy = window_mean(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * cov_xy + SSIM_C2)
    den = (mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (var_x + var_y + SSIM_C2)
    return num / den


def _masked_mean(values: Tensor, mask: Tensor | None) -> Tensor:
    """Mean of ``values`` (``B,C,h,w``) over the pixels where ``mask`` (``B,1,h,w``, 0/1) is set.

    The pixel count is clamped to 1 so an all-invalid mask yields 0 (with zero gradient), not NaN.
    """
    if mask is None:
        return values.mean()
    weight = mask.to(values.dtype).expand_as(values)
    return (values * weight).sum() / weight.sum().clamp_min(1.0)


def appearance_loss(
    target: Tensor,
    estimate: Tensor,
    alpha: float = 0.85,
    charb_alpha: float = 0.45,
    charb_eps: float = 1e-3,
    mask: Tensor | None = None,
) -> Tensor:
    """Photometric reconstruction loss ``α·mean ρ(clip((1-SSIM)/2, 0, 1)) + (1-α)·mean ρ(|I - Ĩ|)``.

    SSIM is the VALID 3x3 map of `ssim` (monodepth's ``(1-SSIM)/2`` scaling keeps the term in [0, 1]).
    Identical images give exactly ``ρ(0) = charb_eps^(2·charb_alpha)``.

    Args:
        target: ``B,C,H,W`` real image ``I``.
        estimate: ``B,C,H,W`` reconstruction ``Ĩ``.
        alpha: SSIM weight ``α_ap`` (the L1 term gets ``1 - α``).
        charb_alpha, charb_eps: Charbonnier parameters, see `charbonnier`.
        mask: optional ``B,1,H,W`` validity (bool or 0/1 float), e.g. from `inverse_warp`; both terms
            then average over valid pixels only (broadcast over channels). For the SSIM term the mask
            is eroded with a 3x3 minimum to the ``H-2,W-2`` map: a window counts only if all its 9
            pixels are valid, since one out-of-image pixel already corrupts its statistics. An empty
            mask gives 0.

    Returns:
        Scalar loss.
    """
    dssim = ((1.0 - ssim(target, estimate)) / 2.0).clamp(0.0, 1.0)
    ssim_mask = None
    if mask is not None:
        # 3x3 min-pool == erosion; as -max_pool(-m) since PyTorch has no min-pool.
        ssim_mask = -F.max_pool2d(-mask.to(target.dtype), kernel_size=3, stride=1)
    ssim_term = _masked_mean(charbonnier(dssim, charb_alpha, charb_eps), ssim_mask)
    l1_term = _masked_mean(charbonnier(target - estimate, charb_alpha, charb_eps), mask)
    return alpha * ssim_term + (1.0 - alpha) * l1_term


def smoothness_loss(disp: Tensor, img: Tensor, charb_alpha: float = 0.45, charb_eps: float = 1e-3) -> Tensor:
    """Edge-aware disparity smoothness ``mean ρ(∂x d·e^{-|∂x I|}) + mean ρ(∂y d·e^{-|∂y I|})``.

    Forward differences ``∂x d = d[:, :, :, x] - d[:, :, :, x+1]`` (``B,1,H,W-1``) and likewise in
    ``y`` (``B,1,H-1,W``); ``|∂I|`` is the mean over colour channels of the absolute image difference,
    so disparity edges are cheap where the image has edges. x and y terms are both used (UnDEMoN v1 and
    the paper; monodepth's code drops the y term). A constant disparity gives the floor
    ``2·charb_eps^(2·charb_alpha)`` (one ``ρ(0)`` per direction), with zero gradient.

    The per-scale weight ``0.1/2^s`` is not applied here; multiply by `smoothness_weight`.

    Args:
        disp: ``B,1,H,W`` disparity at one scale.
        img: ``B,3,H,W`` image at the same scale.
        charb_alpha, charb_eps: Charbonnier parameters, see `charbonnier`.

    Returns:
        Scalar loss.
    """
    d_dx = disp[..., :, :-1] - disp[..., :, 1:]
    d_dy = disp[..., :-1, :] - disp[..., 1:, :]
    w_x = torch.exp(-(img[..., :, :-1] - img[..., :, 1:]).abs().mean(dim=1, keepdim=True))
    w_y = torch.exp(-(img[..., :-1, :] - img[..., 1:, :]).abs().mean(dim=1, keepdim=True))
    term_x = charbonnier(d_dx * w_x, charb_alpha, charb_eps).mean()
    term_y = charbonnier(d_dy * w_y, charb_alpha, charb_eps).mean()
    return term_x + term_y


def smoothness_weight(scale: int, base: float = 0.1) -> float:
    """Paper's per-scale smoothness weight ``λ_ds = base / 2^scale`` (scale 0 = full resolution)."""
    return base / 2**scale


def lr_consistency_loss(disp_l: Tensor, disp_r: Tensor, padding_mode: PaddingMode = "border") -> Tensor:
    """Left-right disparity consistency ``mean |d_l - d_{r→l}| + mean |d_r - d_{l→r}|`` (plain L1).

    ``d_{r→l} = warp_horizontal(d_r, -d_l)`` is the right disparity seen from the left view and
    ``d_{l→r} = warp_horizontal(d_l, d_r)`` the converse. This is the paper's L1 equation rather than
    UnDEMoN v1's Charbonnier-wrapped map, so a consistent pair costs exactly 0 instead of the floor
    ``2·ε^(2α)``; the gradient differs from v1's only near a perfect match.

    Args:
        disp_l, disp_r: ``B,1,H,W`` left and right disparities (fractions of width).
        padding_mode: how the warp reads beyond the image, see `warp_horizontal`. Default ``"border"``
            replicates the edge disparity: columns that leave the other view (the leftmost ``d_l·W`` of
            the left view) then compare against the nearest visible disparity, so a consistent pair
            such as a constant one costs exactly 0 everywhere. ``"zeros"`` is monodepth's exact
            behaviour: those columns read disparity 0 and cost ``|d|`` even for a consistent pair.

    Returns:
        Scalar loss.
    """
    # Both directions in one warp, [d_{r→l}; d_{l→r}]; the halves have equal size, so the sum of their
    # means is twice the mean over both.
    warped = warp_horizontal(torch.cat((disp_r, disp_l)), torch.cat((-disp_l, disp_r)), padding_mode)
    return 2.0 * (torch.cat((disp_l, disp_r)) - warped).abs().mean()

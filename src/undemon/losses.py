"""Training losses of UnDEMoN 2.0, as pure functions on tensors.

Following UnDEMoN v1, photometric and smoothness maps are wrapped in the generalised Charbonnier
penalty ``ρ(x) = (x² + ε²)^α`` before averaging; ``ρ(0) = ε^(2α)`` (≈ 2e-3 for the defaults) is the
floor such a term reaches at a perfect match. The left-right consistency term is the paper's plain L1
(eq. for ``L_lr``), so a consistent disparity pair costs exactly 0.

Per-scale weighting is left to the caller: losses are computed at one scale, and `smoothness_weight`
gives the paper's ``λ_ds = 0.1/2^s``.
"""

from __future__ import annotations

from typing import Any, Literal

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
    shifted views, which is faster than pooling on the CPU and which ``torch.compile`` fuses with the
    rest of SSIM into pointwise kernels.
    """
    rows = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    return (rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]) * (1.0 / 9.0)


def _box_sum3x3(x: Tensor) -> Tensor:
    """Sum over each 3x3 window (`box_mean3x3` without the 1/9): ``B,C,H,W`` -> ``B,C,H-2,W-2``."""
    rows = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    return rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]


def ssim(x: Tensor, y: Tensor, padding: Literal["valid", "reflect"] = "valid") -> Tensor:
    """SSIM index map with a 3x3 box window (monodepth), not the loss.

    ``SSIM = (2μxμy + C1)(2σxy + C2) / ((μx² + μy² + C1)(σx² + σy² + C2))`` with local means over 3x3
    windows at stride 1 (`box_mean3x3`, monodepth's average pooling), ``σ² = E[x²] - μ²``,
    ``σxy = E[xy] - μxμy``, ``C1 = 0.01²``, ``C2 = 0.03²`` (images in [0, 1]).

    Args:
        x, y: ``B,C,H,W`` images.
        padding: ``"valid"`` (monodepth, UnDEMoN): no padding, map ``B,C,H-2,W-2``; map pixel ``(i, j)``
            is the window centred on image pixel ``(i+1, j+1)``. ``"reflect"`` (monodepth2): 1-px
            reflection padding, map ``B,C,H,W``.

    Returns:
        SSIM map, 1 where the windows are identical. In float32, ``E[x²] - μ²`` keeps ~1e-7 of
        rounding next to ``C2``, so near-constant windows are accurate to ~1e-4 only (as in monodepth).
    """
    return _ssim_terms(_pad(x, padding), _pad(y, padding))[0]


def _ssim_terms(x: Tensor, y: Tensor) -> tuple[Tensor, ...]:
    """SSIM map and the window sums its derivative needs: ``(S, Sx, Sy, A1, A2, B1, B2, A1·A2, B1·B2)``.

    Written with the 3x3 window *sums* ``Sx = 9μx``, ``Sy``, ``Sxy = 9E[xy]``, ``Sxx``, ``Syy``, which
    scales both factors of numerator and denominator by 81 and so leaves ``S`` unchanged:
    ``S = A1·A2 / (B1·B2)`` with ``A1 = 2SxSy + 81C1``, ``A2 = 2(9Sxy - SxSy) + 81C2``,
    ``B1 = Sx² + Sy² + 81C1``, ``B2 = (9Sxx - Sx²) + (9Syy - Sy²) + 81C2`` — fewer passes over memory
    than the mean form (no 1/9 products). The ``A`` and ``B`` factors are built with the same operations
    in the same order, so identical images give ``S = 1`` exactly."""
    c1 = x.new_tensor(81 * SSIM_C1)
    c2 = x.new_tensor(81 * SSIM_C2)
    s_x, s_y = _box_sum3x3(x), _box_sum3x3(y)
    p_xy, p_xx, p_yy = s_x * s_y, s_x * s_x, s_y * s_y
    # -(9·S_ab - S_a·S_b) = -81·σ_ab, one rounding order for all three
    n_xy = torch.sub(p_xy, _box_sum3x3(x * y), alpha=9.0)
    n_xx = torch.sub(p_xx, _box_sum3x3(x * x), alpha=9.0)
    n_yy = torch.sub(p_yy, _box_sum3x3(y * y), alpha=9.0)
    a1 = torch.add(c1, p_xy, alpha=2.0)
    b1 = torch.add(c1, p_xx + p_yy)
    a2 = torch.add(c2, n_xy, alpha=-2.0)
    b2 = torch.sub(c2, n_xx + n_yy)
    num, den = a1 * a2, b1 * b2
    return num / den, s_x, s_y, a1, a2, b1, b2, num, den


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
            mask gives 0. No gradient flows into the mask.

    Returns:
        Scalar loss, differentiable in ``target`` and ``estimate`` (hand-written backward,
        `_AppearanceLoss`).
    """
    return _AppearanceLoss.apply(target, estimate, mask, alpha, charb_alpha, charb_eps)


def _charbonnier_and_slope(x: Tensor, alpha: float, eps: float, scale: float = 1.0) -> tuple[Tensor, Tensor]:
    """``(ρ(x), scale·ρ'(x))`` with ``ρ' = 2α·x·(x² + ε²)^(α-1) = 2α·x·ρ(x)/(x² + ε²)``, sharing one power."""
    q = torch.addcmul(x.new_tensor(eps * eps), x, x)
    rho = q.pow(alpha)
    return rho, rho.div(q).mul_(x).mul_(2.0 * alpha * scale)


def _box_sum3x3_adjoint(grad: Tensor) -> Tensor:
    """The adjoint of `_box_sum3x3`: ``B,C,h,w`` -> ``B,C,h+2,w+2`` (each input pixel gathers every window
    it belongs to), i.e. the window sum of the gradient zero-padded by 2."""
    return _box_sum3x3(F.pad(grad, (2, 2, 2, 2)))


def _weights(mask: Tensor | None, like: Tensor) -> tuple[Tensor | None, float | Tensor]:
    """A mean of ``like`` over the pixels where ``mask`` (``B,1,h,w``, 0/1, broadcast over channels) is
    set: ``(weight, 1 / count)``. The count is clamped to 1 so an all-invalid mask yields 0 (with zero
    gradient), not NaN; without a mask, ``(None, 1 / numel)``."""
    if mask is None:
        return None, 1.0 / like.numel()
    weight = mask.to(like.dtype)
    count = weight.sum() * (like.numel() // weight.numel())
    return weight, 1.0 / count.clamp_min(1.0)


def _weighted_sum(values: Tensor, weight: Tensor | None) -> Tensor:
    return values.sum() if weight is None else (values * weight).sum()


class _AppearanceLoss(torch.autograd.Function):
    """`appearance_loss` with a hand-written backward.

    The composed version leaves autograd ~150 elementwise nodes per call (SSIM's five window means and
    their products, two Charbonnier chains, the masks), each with its own saved tensors and a pass over
    memory; the training step calls it 16 times. Here the forward runs without a graph (in place where
    it can) and saves only the per-window coefficients of the SSIM derivative, and the backward is a
    few fused expressions. With ``G = ∂L/∂S`` per window and the window sums of `_ssim_terms`,

    ``∂L/∂y = Σᵀ[2GS·(Sx·d1 + Sy·d2)] + 2y·Σᵀ[-9GS/B2] + x·Σᵀ[18GS/A2]`` (symmetrically for ``x``),
    ``d1 = 1/A1 - 1/A2``, ``d2 = 1/B2 - 1/B1``, ``Σᵀ`` the adjoint of the 3x3 window sum. Equal to the
    composed autograd gradient to float rounding (tests/test_losses.py checks it against the
    composition and by finite differences).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        target: Tensor,
        estimate: Tensor,
        mask: Tensor | None,
        alpha: float,
        charb_alpha: float,
        charb_eps: float,
    ) -> Tensor:
        x, y = target, estimate
        need_x, need_y = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        s, s_x, s_y, a1, a2, b1, b2, num, den = _ssim_terms(x, y)
        ssim_mask = None
        if mask is not None:
            # 3x3 min-pool == erosion; as -max_pool(-m) since PyTorch has no min-pool.
            ssim_mask = -F.max_pool2d(-mask.to(x.dtype), kernel_size=3, stride=1)
        w_s, inv_s = _weights(ssim_mask, s)
        w_l, inv_l = _weights(mask, x)

        dssim = s.mul(-0.5).add_(0.5)
        clamped = dssim.clamp(0.0, 1.0)
        # dL/dS per window without the incoming gradient: α·w/N·ρ'(dssim)·(-1/2), zero where the clamp
        # cut (autograd's clamp passes the gradient on its bounds, as here).
        rho_s, g = _charbonnier_and_slope(clamped, charb_alpha, charb_eps, scale=-0.5 * alpha)
        ssim_term = _weighted_sum(rho_s, w_s) * inv_s
        g = torch.where(clamped == dssim, g, 0.0).mul_(inv_s)
        if w_s is not None:
            g.mul_(w_s)
        gs = g.mul_(s)  # G·S
        d1 = (a2 - a1).div_(num)  # 1/A1 - 1/A2
        d2 = (b1 - b2).div_(den)  # 1/B2 - 1/B1
        k_xy = gs.div(a2).mul_(18.0)
        k_sq = gs.div(b2).mul_(-9.0)
        k_y = torch.addcmul(s_x * d1, s_y, d2).mul_(gs).mul_(2.0) if need_y else None
        k_x = torch.addcmul(s_y * d1, s_x, d2).mul_(gs).mul_(2.0) if need_x else None

        rho_l, g_l = _charbonnier_and_slope(x - y, charb_alpha, charb_eps, scale=-(1.0 - alpha))
        l1_term = _weighted_sum(rho_l, w_l) * inv_l
        g_l.mul_(inv_l)  # dL/dy of the L1 term without the incoming gradient
        if w_l is not None:
            g_l.mul_(w_l)
        ctx.save_for_backward(x, y, k_x, k_y, k_xy, k_sq, g_l)
        return alpha * ssim_term + (1.0 - alpha) * l1_term

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        x, y, k_x, k_y, k_xy, k_sq, g_l = ctx.saved_tensors
        adj_xy = _box_sum3x3_adjoint(k_xy)
        adj_sq = _box_sum3x3_adjoint(k_sq)
        grad_x = grad_y = None
        if k_y is not None:
            grad_y = _box_sum3x3_adjoint(k_y).addcmul_(y, adj_sq, value=2.0).addcmul_(x, adj_xy)
            grad_y = grad_y.add_(g_l).mul_(grad)
        if k_x is not None:
            grad_x = _box_sum3x3_adjoint(k_x).addcmul_(x, adj_sq, value=2.0).addcmul_(y, adj_xy)
            grad_x = grad_x.sub_(g_l).mul_(grad)
        return grad_x, grad_y, None, None, None, None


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
        img: ``B,3,H,W`` image at the same scale, without gradient (it only weights the penalty).
        charb_alpha, charb_eps: Charbonnier parameters, see `charbonnier`.

    Returns:
        Scalar loss, differentiable in ``disp`` (hand-written backward, `_SmoothnessLoss`).
    """
    if img.requires_grad:
        raise ValueError("smoothness_loss: the image only weights the penalty; pass it without gradient")
    return _SmoothnessLoss.apply(disp, img, charb_alpha, charb_eps)


class _SmoothnessLoss(torch.autograd.Function):
    """`smoothness_loss` with a hand-written backward: per direction, ``u = ∂d·w`` with the image weight
    ``w = e^{-|∂I|}`` (no gradient), and ``∂L/∂d`` scatters ``ρ'(u)·w/N`` back onto the two pixels of
    each difference (+ on the first, - on the second). Saves two coefficient maps instead of autograd's
    chain of slices, products and powers."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, disp: Tensor, img: Tensor, charb_alpha: float, charb_eps: float
    ) -> Tensor:
        d_dx = disp[..., :, :-1] - disp[..., :, 1:]
        d_dy = disp[..., :-1, :] - disp[..., 1:, :]
        w_x = torch.exp(-(img[..., :, :-1] - img[..., :, 1:]).abs().mean(dim=1, keepdim=True))
        w_y = torch.exp(-(img[..., :-1, :] - img[..., 1:, :]).abs().mean(dim=1, keepdim=True))
        rho_x, slope_x = _charbonnier_and_slope(d_dx * w_x, charb_alpha, charb_eps)
        rho_y, slope_y = _charbonnier_and_slope(d_dy * w_y, charb_alpha, charb_eps)
        ctx.save_for_backward(slope_x * w_x / rho_x.numel(), slope_y * w_y / rho_y.numel())
        ctx.disp_shape = disp.shape
        return rho_x.mean() + rho_y.mean()

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        c_x, c_y = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        # Each forward difference d[i] - d[i+1] adds +c to pixel i and -c to pixel i+1.
        grad_disp = (
            F.pad(c_x, (0, 1)) - F.pad(c_x, (1, 0)) + F.pad(c_y, (0, 0, 0, 1)) - F.pad(c_y, (0, 0, 1, 0))
        )
        return grad_disp * grad, None, None, None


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

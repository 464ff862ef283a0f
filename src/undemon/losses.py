"""Training losses of UnDEMoN 2.0 as per-pixel maps and their reductions (pure functions on tensors).

Every photometric, smoothness and consistency loss is first a **map**: a :class:`LossMap` holding a
per-pixel loss ``value: B,1,H,W`` at the size of its target and a ``weight`` saying where (and how much)
each pixel counts; the scalar loss is a reduction of the maps (:meth:`LossMap.mean`). A loss with parts
of different support, such as SSIM (defined at 3x3 window centres only, "valid" padding) and L1 (every
pixel), returns one map per part, each with its own weight; its scalar is the sum of their means. So a
new loss term can take a per-pixel minimum over sources, mask pixels or re-weight them before reducing
(docs/extending.md).

Following UnDEMoN v1, photometric and smoothness maps are wrapped in the generalised Charbonnier
penalty ``ρ(x) = (x² + ε²)^α``; ``ρ(0) = ε^(2α)`` (≈ 2e-3 for the defaults) is the floor such a term
reaches at a perfect match. The left-right consistency map is the paper's plain L1 (eq. for ``L_lr``),
so a consistent disparity pair costs exactly 0.

Per-scale weighting is left to the caller: maps are computed at one scale, and `smoothness_weight`
gives the paper's ``λ_ds = 0.1/2^s``.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from undemon.geometry import PaddingMode, warp_horizontal

__all__ = [
    "LossMap",
    "appearance_loss",
    "appearance_maps",
    "charbonnier",
    "lr_consistency_loss",
    "lr_consistency_maps",
    "smoothness_loss",
    "smoothness_maps",
    "smoothness_weight",
    "ssim",
    "sum_of_means",
]

SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


class LossMap(NamedTuple):
    """A per-pixel loss and where it counts.

    Attributes:
        value: ``B,1,H,W`` loss of each pixel.
        weight: ``B,1,H,W`` or broadcastable to it (0/1 validity or soft weights, no gradient) or
            ``None``: every pixel counts once.
    """

    value: Tensor
    weight: Tensor | None = None

    def mean(self) -> Tensor:
        """``Σ value·weight / Σ weight`` (the plain mean without a weight); an all-zero weight gives 0
        with zero gradient, not NaN."""
        if self.weight is None:
            return self.value.mean()
        weight = self.weight.to(self.value.dtype).expand_as(self.value)
        return (self.value * weight).sum() / weight.sum().clamp_min(1.0)

    def masked(self, mask: Tensor | None) -> LossMap:
        """The same map counting only where ``mask`` (``B,1,H,W`` or broadcastable to it, e.g. ``B,1,1,1``
        per sample; bool, 0/1 or soft weights) is set as well."""
        if mask is None:
            return self
        mask = mask.to(self.value.dtype)
        return LossMap(self.value, mask if self.weight is None else self.weight * mask)


def sum_of_means(maps: tuple[LossMap, ...] | list[LossMap]) -> Tensor:
    """The scalar of a loss given as maps: the sum of each map's (weighted) mean."""
    total = maps[0].mean()
    for m in maps[1:]:
        total = total + m.mean()
    return total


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


def _box_sum3x3(x: Tensor) -> Tensor:
    """Sum over each 3x3 window, no padding, as separable sums of shifted views (faster than pooling on
    the CPU): ``B,C,H,W`` -> ``B,C,H-2,W-2``."""
    rows = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    return rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]


def _min3x3(x: Tensor) -> Tensor:
    """Minimum over each 3x3 window, no padding (an erosion of a 0/1 mask), as separable minima of
    shifted views: ``B,C,H,W`` -> ``B,C,H-2,W-2``. The same values as ``-max_pool2d(-x, 3, stride=1)``
    (a minimum is exact in any order), without the pooling's index bookkeeping."""
    rows = torch.minimum(torch.minimum(x[..., :, :-2], x[..., :, 1:-1]), x[..., :, 2:])
    return torch.minimum(torch.minimum(rows[..., :-2, :], rows[..., 1:-1, :]), rows[..., 2:, :])


def ssim(x: Tensor, y: Tensor, padding: Literal["valid", "reflect"] = "valid") -> Tensor:
    """SSIM index map with a 3x3 box window (monodepth), not the loss.

    ``SSIM = (2μxμy + C1)(2σxy + C2) / ((μx² + μy² + C1)(σx² + σy² + C2))`` with local means over 3x3
    windows at stride 1 (monodepth's average pooling), ``σ² = E[x²] - μ²``, ``σxy = E[xy] - μxμy``,
    ``C1 = 0.01²``, ``C2 = 0.03²`` (images in [0, 1]).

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
    """SSIM map and the window sums its derivative needs: ``(S, Sx, Sy, A1, A2, B1, B2, B1·B2)``.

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
    den = b1 * b2
    return (a1 * a2) / den, s_x, s_y, a1, a2, b1, b2, den


def appearance_maps(
    target: Tensor,
    estimate: Tensor,
    alpha: float = 0.85,
    charb_alpha: float = 0.45,
    charb_eps: float = 1e-3,
    mask: Tensor | None = None,
) -> tuple[LossMap, LossMap]:
    """The photometric reconstruction error as two per-pixel maps at the target's size: ``(ssim, l1)``.

    - ``ssim``: ``α·ρ(clip((1-SSIM)/2, 0, 1))`` of the 3x3 window centred on each pixel (`ssim`'s
      "valid" windows, monodepth's ``(1-SSIM)/2`` scaling keeps it in [0, 1]), averaged over the colour
      channels. The 1-px border has no full window: weight 0 there (explicit zero padding of the map).
      With ``mask``, a window counts only if all its 9 pixels are valid (one out-of-image pixel already
      corrupts its statistics): the mask eroded with a 3x3 minimum.
    - ``l1``: ``(1-α)·ρ(I - Ĩ)`` averaged over the colour channels, weight ``mask``.

    `sum_of_means` of the two is the paper's appearance loss ``α·mean ρ(SSIM part) + (1-α)·mean ρ(|I-Ĩ|)``
    (`appearance_loss`); identical images give exactly ``ρ(0) = charb_eps^(2·charb_alpha)``.

    Args:
        target: ``B,C,H,W`` real image ``I`` (``H, W >= 3``).
        estimate: ``B,C,H,W`` reconstruction ``Ĩ``.
        alpha: SSIM weight ``α_ap`` (the L1 part gets ``1 - α``).
        charb_alpha, charb_eps: Charbonnier parameters, see `charbonnier`.
        mask: optional ``B,1,H,W`` validity (bool or 0/1 float), e.g. from `inverse_warp`. No gradient
            flows into it.

    Returns:
        Two :class:`LossMap` of ``B,1,H,W``, differentiable in ``target`` and ``estimate`` through one
        hand-written backward (`_PhotometricMaps`).
    """
    ssim_value, l1_value = _PhotometricMaps.apply(target, estimate, alpha, charb_alpha, charb_eps)
    border = target.new_zeros((1, 1, *target.shape[-2:]))
    border[..., 1:-1, 1:-1] = 1.0
    if mask is None:
        ssim_weight, l1_weight = border, None
    else:
        mask = mask.to(target.dtype)
        ssim_weight = F.pad(_min3x3(mask), (1, 1, 1, 1))
        l1_weight = mask
    return LossMap(F.pad(ssim_value, (1, 1, 1, 1)), ssim_weight), LossMap(l1_value, l1_weight)


def appearance_loss(
    target: Tensor,
    estimate: Tensor,
    alpha: float = 0.85,
    charb_alpha: float = 0.45,
    charb_eps: float = 1e-3,
    mask: Tensor | None = None,
) -> Tensor:
    """Photometric reconstruction loss ``α·mean ρ(clip((1-SSIM)/2, 0, 1)) + (1-α)·mean ρ(|I - Ĩ|)``: the
    scalar of `appearance_maps` (same arguments); an empty mask gives 0."""
    return sum_of_means(appearance_maps(target, estimate, alpha, charb_alpha, charb_eps, mask))


def _charbonnier_and_slope(x: Tensor, alpha: float, eps: float, scale: float = 1.0) -> tuple[Tensor, Tensor]:
    """``(ρ(x), scale·ρ'(x))`` with ``ρ' = 2α·x·(x² + ε²)^(α-1) = 2α·x·ρ(x)/(x² + ε²)``, sharing one power."""
    q = torch.addcmul(x.new_tensor(eps * eps), x, x)
    rho = q.pow(alpha)
    return rho, rho.div(q).mul_(x).mul_(2.0 * alpha * scale)


def _box_sum3x3_adjoint(grad: Tensor) -> Tensor:
    """The adjoint of `_box_sum3x3`: ``B,C,h,w`` -> ``B,C,h+2,w+2`` (each input pixel gathers every window
    it belongs to), i.e. the window sum of the gradient zero-padded by 2."""
    return _box_sum3x3(F.pad(grad, (2, 2, 2, 2)))


class _PhotometricMaps(torch.autograd.Function):
    """The two maps of `appearance_maps` (before padding and weights) with a hand-written backward.

    Forward: ``(α·mean_c ρ(clip((1-S)/2)): B,1,H-2,W-2, (1-α)·mean_c ρ(x - y): B,1,H,W)``. Composed,
    autograd would keep ~150 elementwise nodes per call (SSIM's five window sums and their products,
    two Charbonnier chains), each with its saved tensors and a pass over memory. Here the forward runs
    without a graph and saves per-window coefficients; with ``G`` the incoming gradient of the SSIM map
    times ``∂ρ/∂S`` and the window sums of `_ssim_terms`,

    ``∂L/∂y = Σᵀ[2G(Sx·e + Sy·f)] + 2y·Σᵀ[-9G·S/B2] + x·Σᵀ[18G·A1/(B1B2)]`` (symmetrically for ``x``),
    ``e = (A2 - A1)/(B1B2)``, ``f = S/B2 - S/B1``, ``Σᵀ`` the adjoint of the 3x3 window sum. Only ``B1``
    and ``B2`` divide, and both are at least ``81·C`` > 0: the numerator factors ``A1``, ``A2`` vanish
    in anti-correlated windows (``2σxy = -C2``) or next to a negative estimate (DISNet's output is not
    bounded), and dividing by them would turn a finite loss into a NaN gradient. Equal to the composed
    autograd gradient to float rounding (tests/test_losses.py checks it against the composition and by
    finite differences).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, target: Tensor, estimate: Tensor, alpha: float, charb_alpha: float, charb_eps: float
    ) -> tuple[Tensor, Tensor]:
        x, y = target, estimate
        need_x, need_y = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        channels = x.shape[1]
        s, s_x, s_y, a1, a2, b1, b2, den = _ssim_terms(x, y)
        dssim = s.mul(-0.5).add_(0.5)
        clamped = dssim.clamp(0.0, 1.0)
        # ∂(map)/∂S per window and channel: α/C·ρ'(dssim)·(-1/2), zero where the clamp cut (autograd's
        # clamp passes the gradient on its bounds, as here).
        rho_s, g = _charbonnier_and_slope(clamped, charb_alpha, charb_eps, scale=-0.5 * alpha / channels)
        ssim_map = rho_s.mean(dim=1, keepdim=True).mul_(alpha)
        g = torch.where(clamped == dssim, g, 0.0)
        k_xy = (a1 / den).mul_(g).mul_(18.0)
        gs_b2 = (s / b2).mul_(g)  # G·S/B2
        k_sq = gs_b2 * -9.0
        k_x = k_y = None
        if need_x or need_y:
            e = (a2 - a1).div_(den).mul_(g)  # G·(A2 - A1)/(B1B2)
            f = gs_b2.sub_((s / b1).mul_(g))  # G·(S/B2 - S/B1)
            k_y = torch.addcmul(s_x * e, s_y, f).mul_(2.0) if need_y else None
            k_x = torch.addcmul(s_y * e, s_x, f).mul_(2.0) if need_x else None
        rho_l, g_l = _charbonnier_and_slope(x - y, charb_alpha, charb_eps, scale=-(1.0 - alpha) / channels)
        l1_map = rho_l.mean(dim=1, keepdim=True).mul_(1.0 - alpha)
        ctx.save_for_backward(x, y, k_x, k_y, k_xy, k_sq, g_l)
        return ssim_map, l1_map

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, grad_ssim: Tensor, grad_l1: Tensor
    ) -> tuple[Tensor | None, ...]:
        x, y, k_x, k_y, k_xy, k_sq, g_l = ctx.saved_tensors
        # The incoming per-window gradient scales every coefficient of its window (broadcast over C).
        adj_xy = _box_sum3x3_adjoint(k_xy * grad_ssim)
        adj_sq = _box_sum3x3_adjoint(k_sq * grad_ssim)
        g_l = g_l * grad_l1  # ∂L/∂y of the L1 map
        grad_x = grad_y = None
        if k_y is not None:
            grad_y = _box_sum3x3_adjoint(k_y * grad_ssim).addcmul_(y, adj_sq, value=2.0).addcmul_(x, adj_xy)
            grad_y = grad_y.add_(g_l)
        if k_x is not None:
            grad_x = _box_sum3x3_adjoint(k_x * grad_ssim).addcmul_(x, adj_sq, value=2.0).addcmul_(y, adj_xy)
            grad_x = grad_x.sub_(g_l)
        return grad_x, grad_y, None, None, None


def smoothness_maps(
    disp: Tensor, img: Tensor, charb_alpha: float = 0.45, charb_eps: float = 1e-3
) -> tuple[LossMap, LossMap]:
    """Edge-aware disparity smoothness as two per-pixel maps at the disparity's size: ``(x, y)``.

    ``x``: ``ρ(∂x d·e^{-|∂x I|})`` with the forward difference ``∂x d = d[..., x] - d[..., x+1]`` stored
    at pixel ``x``; the last column has no difference (weight 0). ``y`` likewise with the last row.
    ``|∂I|`` is the mean over colour channels of the absolute image difference, so disparity edges are
    cheap where the image has edges. x and y terms are both used (UnDEMoN v1 and the paper; monodepth's
    code drops the y term). A constant disparity gives the floor ``charb_eps^(2·charb_alpha)`` in each
    map, with zero gradient.

    Args:
        disp: ``B,1,H,W`` disparity at one scale.
        img: ``B,3,H,W`` image at the same scale, without gradient (it only weights the penalty).
        charb_alpha, charb_eps: Charbonnier parameters, see `charbonnier`.

    Returns:
        Two :class:`LossMap` of ``B,1,H,W``, differentiable in ``disp`` (hand-written backward,
        `_SmoothnessMaps`).
    """
    if img.requires_grad:
        raise ValueError("smoothness_maps: the image only weights the penalty; pass it without gradient")
    rho_x, rho_y = _SmoothnessMaps.apply(disp, img, charb_alpha, charb_eps)
    h, w = disp.shape[-2:]
    weight_x, weight_y = disp.new_ones((1, 1, h, w)), disp.new_ones((1, 1, h, w))
    weight_x[..., -1] = 0.0
    weight_y[..., -1, :] = 0.0
    return LossMap(F.pad(rho_x, (0, 1)), weight_x), LossMap(F.pad(rho_y, (0, 0, 0, 1)), weight_y)


def smoothness_loss(disp: Tensor, img: Tensor, charb_alpha: float = 0.45, charb_eps: float = 1e-3) -> Tensor:
    """Edge-aware smoothness ``mean ρ(∂x d·e^{-|∂x I|}) + mean ρ(∂y d·e^{-|∂y I|})``: the scalar of
    `smoothness_maps` (same arguments). The per-scale weight ``0.1/2^s`` is not applied here; multiply by
    `smoothness_weight`."""
    return sum_of_means(smoothness_maps(disp, img, charb_alpha, charb_eps))


class _SmoothnessMaps(torch.autograd.Function):
    """The two maps of `smoothness_maps` (before padding) with a hand-written backward: per direction,
    ``u = ∂d·w`` with the image weight ``w = e^{-|∂I|}`` (no gradient), and ``∂L/∂d`` scatters
    ``ρ'(u)·w`` times the incoming gradient back onto the two pixels of each difference (+ on the first,
    - on the second). Saves two coefficient maps instead of autograd's chain of slices, products and
    powers."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, disp: Tensor, img: Tensor, charb_alpha: float, charb_eps: float
    ) -> tuple[Tensor, Tensor]:
        d_dx = disp[..., :, :-1] - disp[..., :, 1:]
        d_dy = disp[..., :-1, :] - disp[..., 1:, :]
        w_x = torch.exp(-(img[..., :, :-1] - img[..., :, 1:]).abs().mean(dim=1, keepdim=True))
        w_y = torch.exp(-(img[..., :-1, :] - img[..., 1:, :]).abs().mean(dim=1, keepdim=True))
        rho_x, slope_x = _charbonnier_and_slope(d_dx * w_x, charb_alpha, charb_eps)
        rho_y, slope_y = _charbonnier_and_slope(d_dy * w_y, charb_alpha, charb_eps)
        ctx.save_for_backward(slope_x.mul_(w_x), slope_y.mul_(w_y))
        return rho_x, rho_y

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, grad_x: Tensor, grad_y: Tensor
    ) -> tuple[Tensor | None, ...]:
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        c_x, c_y = ctx.saved_tensors
        c_x, c_y = c_x * grad_x, c_y * grad_y
        # Each forward difference d[i] - d[i+1] adds +c to pixel i and -c to pixel i+1.
        grad_disp = (
            F.pad(c_x, (0, 1)) - F.pad(c_x, (1, 0)) + F.pad(c_y, (0, 0, 0, 1)) - F.pad(c_y, (0, 0, 1, 0))
        )
        return grad_disp, None, None, None


def smoothness_weight(scale: int, base: float = 0.1) -> float:
    """Paper's per-scale smoothness weight ``λ_ds = base / 2^scale`` (scale 0 = full resolution)."""
    return base / 2**scale


def lr_consistency_maps(disp_l: Tensor, disp_r: Tensor, padding_mode: PaddingMode = "border") -> LossMap:
    """Left-right disparity consistency as a per-pixel map of both views: ``2B,1,H,W`` rows
    ``[|d_l - d_{r→l}|; |d_r - d_{l→r}|]`` (the paper's plain L1).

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
    """
    warped = warp_horizontal(torch.cat((disp_r, disp_l)), torch.cat((-disp_l, disp_r)), padding_mode)
    return LossMap((torch.cat((disp_l, disp_r)) - warped).abs())


def lr_consistency_loss(disp_l: Tensor, disp_r: Tensor, padding_mode: PaddingMode = "border") -> Tensor:
    """``mean |d_l - d_{r→l}| + mean |d_r - d_{l→r}|``: the views' sum of `lr_consistency_maps` (the
    halves have equal size, so the sum of their means is twice the mean over both)."""
    return 2.0 * lr_consistency_maps(disp_l, disp_r, padding_mode).mean()

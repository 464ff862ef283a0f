"""Known-answer tests for undemon.losses."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from undemon.geometry import warp_horizontal
from undemon.losses import (
    LossMap,
    appearance_loss,
    appearance_maps,
    charbonnier,
    lr_consistency_loss,
    lr_consistency_maps,
    smoothness_loss,
    smoothness_maps,
    smoothness_weight,
    ssim,
    sum_of_means,
)

C1, C2 = 0.01**2, 0.03**2
FLOOR = (1e-3) ** (2 * 0.45)  # ρ(0) with the default Charbonnier parameters


def texture(b: int, c: int, h: int, w: int) -> torch.Tensor:
    y = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1)
    x = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w)
    phase = torch.arange(b * c, dtype=torch.float32).view(b, c, 1, 1)
    return (
        0.5 + 0.25 * torch.sin(0.31 * x + 0.17 * y + phase) + 0.2 * torch.cos(0.13 * x - 0.23 * y + 2 * phase)
    )


# ------------------------------------------------------------------------------------ charbonnier


def test_charbonnier_hand_values() -> None:
    assert charbonnier(torch.tensor(0.0)).item() == pytest.approx(FLOOR, rel=1e-6)
    # (3² + 4²)^0.5 = 5, and the penalty is even.
    torch.testing.assert_close(
        charbonnier(torch.tensor([3.0, -3.0]), alpha=0.5, eps=4.0), torch.tensor([5.0, 5.0])
    )
    assert charbonnier(torch.zeros(2, 3, 4, 5)).shape == (2, 3, 4, 5)


# ------------------------------------------------------------------------------------------ ssim


def test_ssim_equals_the_average_pooling_formula_with_its_gradient() -> None:
    """The window-sum SSIM against monodepth's formula with 3x3 average pooling (the reference)."""
    x = texture(2, 3, 9, 13).double().requires_grad_()
    y = (0.8 * texture(2, 3, 9, 13).flip(-1) + 0.1).double().requires_grad_()

    def pooled(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        mean = lambda t: F.avg_pool2d(t, kernel_size=3, stride=1)
        mu_a, mu_b = mean(a), mean(b)
        var_a, var_b, cov = mean(a * a) - mu_a**2, mean(b * b) - mu_b**2, mean(a * b) - mu_a * mu_b
        return (2 * mu_a * mu_b + C1) * (2 * cov + C2) / ((mu_a**2 + mu_b**2 + C1) * (var_a + var_b + C2))

    ours, reference = ssim(x, y), pooled(x, y)
    torch.testing.assert_close(ours, reference, rtol=1e-10, atol=1e-12)
    weights = torch.rand(2, 3, 7, 11, dtype=torch.float64)
    got = torch.autograd.grad((ours * weights).sum(), (x, y))
    expected = torch.autograd.grad((reference * weights).sum(), (x, y))
    for a, e in zip(got, expected, strict=True):
        torch.testing.assert_close(a, e, rtol=1e-10, atol=1e-12)


def test_ssim_of_identical_images_is_one() -> None:
    x = texture(2, 3, 10, 12)
    valid = ssim(x, x)
    assert valid.shape == (2, 3, 8, 10)
    torch.testing.assert_close(valid, torch.ones_like(valid), atol=1e-5, rtol=0)
    same = ssim(x, x, padding="reflect")
    assert same.shape == (2, 3, 10, 12)
    torch.testing.assert_close(same, torch.ones_like(same), atol=1e-5, rtol=0)


def test_ssim_against_constant_image_hand_value() -> None:
    # x = single 1 in a 3x3 window of zeros: μx = 1/9, σx² = 1/9 - 1/81 = 8/81; y = 0.5 constant:
    # μy = 0.5, σy = σxy = 0.
    x = torch.zeros(1, 1, 3, 3)
    x[0, 0, 1, 1] = 1.0
    y = torch.full((1, 1, 3, 3), 0.5)
    expected = (2 * (1 / 9) * 0.5 + C1) * C2 / (((1 / 81) + 0.25 + C1) * (8 / 81 + C2))
    out = ssim(x, y)
    assert out.shape == (1, 1, 1, 1)
    assert out.item() == pytest.approx(expected, rel=1e-4)
    assert expected == pytest.approx(0.003827, abs=1e-6)


def test_ssim_reflect_interior_equals_valid_map() -> None:
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(1, 3, 7, 9, generator=g), torch.rand(1, 3, 7, 9, generator=g)
    torch.testing.assert_close(ssim(x, y, padding="reflect")[..., 1:-1, 1:-1], ssim(x, y))


def test_ssim_reflect_corner_window_mirrors_without_repeating_the_edge() -> None:
    # Reflection padding mirrors about the edge pixel: the corner window uses rows/cols (1, 0, 1).
    g = torch.Generator().manual_seed(1)
    x, y = torch.rand(1, 2, 5, 6, generator=g), torch.rand(1, 2, 5, 6, generator=g)
    idx = torch.tensor([1, 0, 1])
    corner = lambda t: t[..., idx, :][..., idx]
    torch.testing.assert_close(ssim(x, y, padding="reflect")[..., :1, :1], ssim(corner(x), corner(y)))


def test_ssim_rejects_unknown_padding() -> None:
    with pytest.raises(ValueError, match="padding"):
        ssim(torch.zeros(1, 1, 3, 3), torch.zeros(1, 1, 3, 3), padding="same")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ appearance


def test_appearance_of_identical_images_is_the_charbonnier_floor() -> None:
    x = texture(2, 3, 8, 10)
    assert appearance_loss(x, x).item() == pytest.approx(FLOOR, rel=1e-5)
    assert appearance_loss(x, x, charb_alpha=0.5, charb_eps=0.01).item() == pytest.approx(0.01, rel=1e-5)


def test_appearance_hand_value_for_constant_images() -> None:
    # Two constants a, b: σ = 0, so SSIM = (2ab + C1)/(a² + b² + C1) and |I - Ĩ| = |a - b|.
    a, b, alpha = 0.5, 0.7, 0.85
    s = (2 * a * b + C1) / (a * a + b * b + C1)
    rho = lambda v: (v * v + 1e-6) ** 0.45
    expected = alpha * rho((1 - s) / 2) + (1 - alpha) * rho(b - a)
    # float64: in float32, E[x²] - μ² leaves ~1e-7 of rounding next to C2 = 9e-4, i.e. ~1e-4 on SSIM.
    target, estimate = (torch.full((1, 3, 5, 5), v, dtype=torch.float64) for v in (a, b))
    loss = appearance_loss(target, estimate, alpha=alpha)
    assert loss.item() == pytest.approx(expected, rel=1e-9)


def test_appearance_mask_excludes_every_window_touching_an_invalid_pixel() -> None:
    target = texture(1, 3, 9, 9)
    estimate = target.clone()
    estimate[..., 4, 4] += 0.5
    mask = torch.ones(1, 1, 9, 9, dtype=torch.bool)
    mask[..., 4, 4] = False
    assert appearance_loss(target, estimate).item() > FLOOR * 1.5
    # Without eroding the mask the 8 other SSIM windows containing (4, 4) would still count.
    assert appearance_loss(target, estimate, mask=mask).item() == pytest.approx(FLOOR, rel=1e-5)


def test_appearance_masked_mean_hand_value() -> None:
    # Only the L1 term differs from its floor; its masked mean covers the 3 valid channels x 10 pixels.
    target = torch.full((1, 3, 4, 5), 0.5)
    estimate = target.clone()
    estimate[..., 0, 0] = 0.9  # invalid pixel
    estimate[..., 3, 4] = 0.6  # valid pixel in no SSIM window that the eroded mask keeps
    mask = torch.zeros(1, 1, 4, 5)
    mask[..., 2:, :] = 1.0
    rho = lambda v: (v * v + 1e-6) ** 0.45
    l1 = (9 * rho(0.0) + rho(0.1)) / 10
    # Eroded mask: SSIM map is 2x3; its row 1 (windows over image rows 1..3) touches row 1 -> all invalid.
    expected = 0.15 * l1  # SSIM term: empty mask contributes 0
    loss = appearance_loss(target, estimate, mask=mask)
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_appearance_empty_mask_is_zero_not_nan() -> None:
    target = texture(1, 3, 6, 6)
    estimate = torch.zeros_like(target, requires_grad=True)
    loss = appearance_loss(target, estimate, mask=torch.zeros(1, 1, 6, 6, dtype=torch.bool))
    loss.backward()
    assert loss.item() == 0.0
    assert estimate.grad is not None and torch.isfinite(estimate.grad).all()


# ------------------------------------------------------------------------------------ smoothness


def test_smoothness_of_constant_disparity_is_the_floor_with_zero_gradient() -> None:
    disp = torch.full((2, 1, 6, 8), 0.1, requires_grad=True)
    loss = smoothness_loss(disp, texture(2, 3, 6, 8))
    loss.backward()
    # One ρ(0) per direction: the constant floor of the Charbonnier penalty, i.e. zero excess.
    assert loss.item() == pytest.approx(2 * FLOOR, rel=1e-6)
    assert disp.grad is not None and disp.grad.abs().max() == 0


@pytest.mark.parametrize("transpose", [False, True])
def test_smoothness_step_is_damped_by_image_edge(transpose: bool) -> None:
    # Disparity step s between columns 3 and 4; image step g at the same place in one of three channels,
    # so |∂I| = g/3 and the step costs ρ(s·e^{-g/3}) instead of ρ(s) on a flat image.
    h, w, s, g = 5, 8, 0.2, 0.9
    disp = torch.zeros(1, 1, h, w)
    disp[..., 4:] = s
    img = torch.full((1, 3, h, w), 0.3)
    img[:, 1, :, 4:] += g
    flat = torch.full_like(img, 0.3)
    if transpose:  # the same step along y exercises the y term
        disp, img, flat = (t.transpose(-1, -2) for t in (disp, img, flat))
    rho = lambda v: (v * v + 1e-6) ** 0.45
    count = h * (w - 1)  # pixels of the difference map along the step direction

    def excess(image: torch.Tensor) -> float:
        # Remove the floors; what remains is the cost of the h step pixels.
        return (smoothness_loss(disp, image).item() - 2 * FLOOR) * count / h

    assert excess(flat) == pytest.approx(rho(s) - FLOOR, rel=1e-4)
    assert excess(img) == pytest.approx(rho(s * math.exp(-g / 3)) - FLOOR, rel=1e-4)


def test_smoothness_weight_per_scale() -> None:
    assert [smoothness_weight(s) for s in range(4)] == [0.1, 0.05, 0.025, 0.0125]
    assert smoothness_weight(2, base=1.0) == 0.25


# ---------------------------------------------------------------------------------- LR consistency


def test_lr_constant_consistent_pair_is_zero() -> None:
    d = torch.full((2, 1, 6, 32), 5 / 32)
    assert lr_consistency_loss(d, d).item() == pytest.approx(0.0, abs=1e-7)


def test_lr_slanted_consistent_pair_is_zero() -> None:
    # Disparities in px: D_l(x) = min(x/2, 4) and D_r(x') = min(x', 4). A left pixel x lands at
    # x' = x - D_l(x), where D_r(x') = D_l(x), and back; both are piecewise linear with kinks at integer
    # columns, so bilinear sampling reproduces them exactly.
    w = 32
    x = torch.arange(w, dtype=torch.float32)
    d_l = (x / 2).clamp(max=4).div(w).expand(1, 1, 3, w)
    d_r = x.clamp(max=4).div(w).expand(1, 1, 3, w)
    torch.testing.assert_close(warp_horizontal(d_r, -d_l), d_l, atol=1e-7, rtol=0)
    assert lr_consistency_loss(d_l, d_r).item() == pytest.approx(0.0, abs=1e-7)
    # The rightmost columns of the right view look beyond the left image: with zero padding they read
    # disparity 0 instead of the replicated 4 px.
    assert lr_consistency_loss(d_l, d_r, padding_mode="zeros").item() > 1e-3


def test_lr_equals_the_two_directions_summed_with_gradients() -> None:
    # The loss warps both directions in one call; it must equal the definition term by term.
    torch.manual_seed(0)
    d_l = (0.05 + 0.1 * torch.rand(2, 1, 5, 24)).requires_grad_()
    d_r = (0.05 + 0.1 * torch.rand(2, 1, 5, 24)).requires_grad_()
    for mode in ("border", "zeros"):
        ref = (d_l - warp_horizontal(d_r, -d_l, mode)).abs().mean() + (
            d_r - warp_horizontal(d_l, d_r, mode)
        ).abs().mean()
        got = lr_consistency_loss(d_l, d_r, padding_mode=mode)
        torch.testing.assert_close(got, ref, atol=1e-7, rtol=1e-6)
        g_ref = torch.autograd.grad(ref, (d_l, d_r))
        g_got = torch.autograd.grad(got, (d_l, d_r))
        for a, b in zip(g_got, g_ref, strict=True):
            torch.testing.assert_close(a, b, atol=1e-7, rtol=1e-5)


def test_lr_inconsistent_constant_pair_hand_value() -> None:
    d_l, d_r = torch.full((1, 1, 4, 16), 0.1), torch.full((1, 1, 4, 16), 0.15)
    assert lr_consistency_loss(d_l, d_r).item() == pytest.approx(2 * 0.05, rel=1e-5)


def test_lr_zero_padding_border_hand_value() -> None:
    # Monodepth semantics: with d = k/W the k out-of-view columns of each view read disparity 0.
    w, k = 32, 5
    d = torch.full((1, 1, 4, w), k / w)
    assert lr_consistency_loss(d, d, padding_mode="zeros").item() == pytest.approx(
        2 * (k / w) * k / w, rel=1e-5
    )


# ------------------------------------------------------------------------------------- gradients


def test_losses_are_differentiable_wrt_disparity() -> None:
    g = torch.Generator().manual_seed(0)
    b, h, w = 2, 8, 16
    left, right = texture(b, 3, h, w), texture(b, 3, h, w).flip(-1)
    disp = (torch.rand(b, 2, h, w, generator=g) * 0.1 + 0.02).requires_grad_()
    d_l, d_r = disp[:, :1], disp[:, 1:]
    losses = {
        "appearance": appearance_loss(left, warp_horizontal(right, -d_l)),
        "smoothness": smoothness_loss(d_l, left),
        "lr": lr_consistency_loss(d_l, d_r),
    }
    for name, loss in losses.items():
        (grad,) = torch.autograd.grad(loss, disp)
        assert torch.isfinite(grad).all(), name
        assert grad.abs().sum() > 0, name


# ----------------------------------------------------------------- hand-written backward vs autograd


def composed_appearance(target, estimate, alpha=0.85, charb_alpha=0.45, charb_eps=1e-3, mask=None):
    """The appearance loss composed of the public pieces, differentiated by autograd (the reference)."""

    def masked_mean(values, m):
        if m is None:
            return values.mean()
        weight = m.to(values.dtype).expand_as(values)
        return (values * weight).sum() / weight.sum().clamp_min(1.0)

    dssim = ((1.0 - ssim(target, estimate)) / 2.0).clamp(0.0, 1.0)
    ssim_mask = None if mask is None else -F.max_pool2d(-mask.to(target.dtype), kernel_size=3, stride=1)
    return alpha * masked_mean(charbonnier(dssim, charb_alpha, charb_eps), ssim_mask) + (
        1.0 - alpha
    ) * masked_mean(charbonnier(target - estimate, charb_alpha, charb_eps), mask)


def composed_smoothness(disp, img, charb_alpha=0.45, charb_eps=1e-3):
    d_dx = disp[..., :, :-1] - disp[..., :, 1:]
    d_dy = disp[..., :-1, :] - disp[..., 1:, :]
    w_x = torch.exp(-(img[..., :, :-1] - img[..., :, 1:]).abs().mean(dim=1, keepdim=True))
    w_y = torch.exp(-(img[..., :-1, :] - img[..., 1:, :]).abs().mean(dim=1, keepdim=True))
    return (
        charbonnier(d_dx * w_x, charb_alpha, charb_eps).mean()
        + charbonnier(d_dy * w_y, charb_alpha, charb_eps).mean()
    )


def _pair(dtype, b=2, h=9, w=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, 3, h, w, generator=g, dtype=torch.float64).to(dtype)
    y = (x + 0.2 * torch.randn(b, 3, h, w, generator=g, dtype=torch.float64).to(dtype)).clamp(0, 1)
    y[0, :, :3, :3] = x[0, :, :3, :3]  # an exact match: SSIM 1, dssim at the clamp's edge
    mask = torch.rand(b, 1, h, w, generator=g) > 0.2
    return x.requires_grad_(), y.requires_grad_(), mask


@pytest.mark.parametrize("masked", [False, True])
def test_appearance_backward_equals_autograd_of_the_composition(masked: bool) -> None:
    for dtype, rtol, atol in ((torch.float64, 1e-10, 1e-13), (torch.float32, 1e-4, 1e-8)):
        x, y, mask = _pair(dtype)
        m = mask if masked else None
        fused = appearance_loss(x, y, mask=m)
        reference = composed_appearance(x, y, mask=m)
        torch.testing.assert_close(fused, reference, rtol=rtol, atol=atol)
        got = torch.autograd.grad(fused, (x, y))
        expected = torch.autograd.grad(reference, (x, y))
        for a, e in zip(got, expected, strict=True):
            torch.testing.assert_close(a, e, rtol=rtol, atol=atol)


def test_appearance_and_smoothness_pass_gradcheck() -> None:
    x, y, mask = _pair(torch.float64, b=1, h=6, w=7)
    assert torch.autograd.gradcheck(lambda a, b: appearance_loss(a, b, mask=mask), (x, y))
    assert torch.autograd.gradcheck(lambda a, b: appearance_loss(a, b), (x, y))
    disp = torch.rand(2, 1, 6, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda d: smoothness_loss(d, x.detach()), (disp,))


def test_smoothness_backward_equals_autograd_of_the_composition() -> None:
    g = torch.Generator().manual_seed(1)
    for dtype, rtol, atol in ((torch.float64, 1e-10, 1e-13), (torch.float32, 1e-4, 1e-8)):
        img = torch.rand(3, 3, 10, 14, generator=g, dtype=torch.float64).to(dtype)
        disp = (0.1 * torch.rand(3, 1, 10, 14, generator=g, dtype=torch.float64)).to(dtype)
        disp[:, :, :4, :4] = 0.05  # flat patch: zero differences
        disp.requires_grad_()
        fused, reference = smoothness_loss(disp, img), composed_smoothness(disp, img)
        torch.testing.assert_close(fused, reference, rtol=rtol, atol=atol)
        (got,) = torch.autograd.grad(fused, disp)
        (expected,) = torch.autograd.grad(reference, disp)
        torch.testing.assert_close(got, expected, rtol=rtol, atol=atol)
    with pytest.raises(ValueError, match="without gradient"):
        smoothness_loss(disp, img.requires_grad_())


# --------------------------------------------------------------------------------------- maps


def test_appearance_maps_have_the_target_size_and_their_means_are_the_loss() -> None:
    x, y, mask = _pair(torch.float64)
    for m in (None, mask):
        ssim_map, l1_map = appearance_maps(x, y, mask=m)
        assert ssim_map.value.shape == l1_map.value.shape == (2, 1, 9, 12)
        assert ssim_map.weight is not None and ssim_map.weight.shape[-2:] == (9, 12)
        # "valid" padding: no full window on the 1-px border, so it never counts.
        border = torch.ones(9, 12, dtype=torch.bool)
        border[1:-1, 1:-1] = False
        assert (ssim_map.weight[..., border] == 0).all()
        torch.testing.assert_close(sum_of_means((ssim_map, l1_map)), composed_appearance(x, y, mask=m))


def test_appearance_map_value_at_a_pixel_is_its_window_and_channel_mean() -> None:
    x, y, _ = _pair(torch.float64)
    ssim_map, l1_map = appearance_maps(x, y, alpha=0.85)
    dssim = ((1.0 - ssim(x, y)) / 2.0).clamp(0.0, 1.0)
    torch.testing.assert_close(ssim_map.value[0, 0, 4, 5], 0.85 * charbonnier(dssim[0, :, 3, 4]).mean())
    torch.testing.assert_close(
        l1_map.value[1, 0, 0, 0], 0.15 * charbonnier(x[1, :, 0, 0] - y[1, :, 0, 0]).mean()
    )


def test_a_per_pixel_reduction_of_the_maps_gets_exact_gradients() -> None:
    """A reduction other than the mean (here a per-pixel minimum over two estimates, monodepth2's)
    differentiates through the hand-written backward exactly as through the composition."""
    x, y, _ = _pair(torch.float64)
    z = (y.detach() * 0.9 + 0.05).requires_grad_()

    def per_pixel_min(maps_a, maps_b):
        err_a = maps_a[0].value + maps_a[1].value
        err_b = maps_b[0].value + maps_b[1].value
        return LossMap(torch.minimum(err_a, err_b), maps_a[0].weight).mean()

    fused = per_pixel_min(appearance_maps(x, y), appearance_maps(x, z))
    assert torch.autograd.gradcheck(
        lambda a, b, c: per_pixel_min(appearance_maps(a, b), appearance_maps(a, c)), (x, y, z)
    )
    assert torch.isfinite(fused)


def test_loss_map_mean_weights_and_masks() -> None:
    value = torch.arange(8, dtype=torch.float32).view(2, 1, 2, 2)
    assert LossMap(value).mean().item() == pytest.approx(3.5)
    weight = torch.zeros(2, 1, 2, 2)
    weight[0, 0, 0, 0] = weight[1, 0, 1, 1] = 1.0
    assert LossMap(value, weight).mean().item() == pytest.approx((0 + 7) / 2)
    assert LossMap(value).masked(weight).mean().item() == pytest.approx(3.5)
    assert LossMap(value, weight).masked(torch.zeros_like(weight)).mean().item() == 0.0


def test_smoothness_and_lr_maps_means_are_the_losses() -> None:
    g = torch.Generator().manual_seed(3)
    img = torch.rand(2, 3, 8, 10, generator=g)
    disp = 0.1 * torch.rand(2, 1, 8, 10, generator=g)
    x_map, y_map = smoothness_maps(disp, img)
    assert x_map.value.shape == y_map.value.shape == (2, 1, 8, 10)
    assert (x_map.weight[..., -1] == 0).all() and (y_map.weight[..., -1, :] == 0).all()
    torch.testing.assert_close(sum_of_means((x_map, y_map)), composed_smoothness(disp, img))
    d_l, d_r = disp, 0.1 * torch.rand(2, 1, 8, 10, generator=g)
    lr = lr_consistency_maps(d_l, d_r)
    assert lr.value.shape == (4, 1, 8, 10)
    torch.testing.assert_close(2.0 * lr.mean(), lr_consistency_loss(d_l, d_r))


# -------------------------------------------------------------------------- no NaN at SSIM zeros


def _cancelling_window(factor: str, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """A 3x3 pair in which the SSIM numerator factor ``A1`` or ``A2`` (`_ssim_terms`) is exactly 0.

    x is one 1 among zeros, y one value v at the same pixel among zeros (window sums ``Sx = 1``,
    ``Sy = Sxy = v``): ``A1 = 81C1 + 2v`` vanishes for ``v = -81C1/2`` and ``A2 = 81C2 + 16v`` for
    ``v = -81C2/16``, exactly, since the halvings are exact in floating point. A negative v is what
    DISNet's unbounded output gives; anti-correlated image windows cancel ``A2`` the same way."""
    c = torch.tensor(81 * (C1 if factor == "A1" else C2), dtype=dtype)
    x = torch.zeros(1, 1, 3, 3, dtype=dtype)
    x[0, 0, 1, 1] = 1.0
    y = torch.zeros(1, 1, 3, 3, dtype=dtype)
    y[0, 0, 1, 1] = -c / 2 if factor == "A1" else -c / 16
    return x, y


@pytest.mark.parametrize("factor", ["A1", "A2"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_appearance_gradient_is_finite_where_an_ssim_numerator_factor_vanishes(
    factor: str, dtype: torch.dtype
) -> None:
    """The cause of the NaN on one repeated pair (docs/results.md): a window's SSIM numerator factor is
    exactly 0; the loss is finite there, and so must be its gradient (the backward divides by the SSIM
    denominators only, which are at least 81·C)."""
    from undemon.losses import _ssim_terms

    x, y = _cancelling_window(factor, dtype)
    terms = _ssim_terms(x, y)
    assert terms[3 if factor == "A1" else 4].item() == 0.0
    y.requires_grad_()
    loss = appearance_loss(x, y)
    (grad,) = torch.autograd.grad(loss, y)
    assert torch.isfinite(loss) and torch.isfinite(grad).all()
    (expected,) = torch.autograd.grad(composed_appearance(x, y), y)
    torch.testing.assert_close(grad, expected, rtol=1e-4, atol=1e-6)


def test_min3x3_is_the_3x3_min_pool() -> None:
    """The erosion of the SSIM weights equals min-pooling (as ``-max_pool2d(-x)``) exactly, on soft
    weights and on a 0/1 mask."""
    from undemon.losses import _min3x3

    g = torch.Generator().manual_seed(0)
    soft = torch.rand(2, 1, 7, 9, generator=g)
    for x in (soft, (soft > 0.2).float()):
        assert torch.equal(_min3x3(x), -F.max_pool2d(-x, kernel_size=3, stride=1))

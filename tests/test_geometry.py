"""Known-answer tests for undemon.geometry (samplers, stereo depth, poses, intrinsics, inverse warp)."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from undemon.geometry import (
    depth_to_disp,
    disp_to_depth,
    image_pyramid,
    inverse_warp,
    mat_to_pose_vec,
    pose_vec_to_mat,
    pyramid_intrinsics,
    scale_intrinsics_corner_origin,
    warp_horizontal,
)


def texture(b: int, c: int, h: int, w: int, shift: float = 0.0) -> torch.Tensor:
    """Smooth analytic texture in [0.05, 0.95]: ``t(x + shift, y)``, different per batch and channel."""
    y = torch.arange(h, dtype=torch.float64).view(1, 1, h, 1)
    x = torch.arange(w, dtype=torch.float64).view(1, 1, 1, w) + shift
    phase = torch.arange(b * c, dtype=torch.float64).view(b, c, 1, 1)
    img = (
        0.5 + 0.25 * torch.sin(0.31 * x + 0.17 * y + phase) + 0.2 * torch.cos(0.13 * x - 0.23 * y + 2 * phase)
    )
    return img.float()


def const(value: float, *shape: int) -> torch.Tensor:
    return torch.full(shape, value)


def intrinsics(b: int, fx: float = 60.0, fy: float = 55.0, cx: float = 12.0, cy: float = 8.0) -> torch.Tensor:
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return K.expand(b, 3, 3).clone()


def ramp(b: int, h: int, w: int) -> torch.Tensor:
    """``B,2,H,W`` image whose channels are the column and row coordinates: bilinear sampling of it is
    exact, so the sampled value *is* the sampled position."""
    v, u = torch.meshgrid(
        torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij"
    )
    return torch.stack((u, v)).expand(b, 2, h, w).clone()


# --------------------------------------------------------------------------------------------- warp


@pytest.mark.parametrize("k", [1, 3, 7])
def test_warp_left_from_right_integer_shift(k: int) -> None:
    b, c, h, w = 2, 3, 12, 40
    left = texture(b, c, h, w)
    right = texture(b, c, h, w, shift=k)  # a left pixel at x appears at x - k in the right view
    est = warp_horizontal(right, const(-k / w, b, 1, h, w))
    torch.testing.assert_close(est[..., k:], left[..., k:], atol=1e-5, rtol=0)
    # Samples at x - k < -1 lie beyond the 1-px zero ramp; x = k - 1 lands on -1 up to rounding of k/W·W.
    assert torch.all(est[..., : k - 1] == 0)
    assert est[..., k - 1].abs().max() < 1e-6


@pytest.mark.parametrize("k", [1, 3, 7])
def test_warp_right_from_left_integer_shift(k: int) -> None:
    b, c, h, w = 2, 3, 12, 40
    left = texture(b, c, h, w)
    right = texture(b, c, h, w, shift=k)
    est = warp_horizontal(left, const(k / w, b, 1, h, w))
    torch.testing.assert_close(est[..., : w - k], right[..., : w - k], atol=1e-5, rtol=0)
    assert torch.all(est[..., w - k + 1 :] == 0)
    assert est[..., w - k].abs().max() < 1e-6


def test_warp_half_pixel_is_neighbour_average_with_zero_ramp() -> None:
    img = texture(1, 2, 5, 9)
    est = warp_horizontal(img, const(0.5 / 9, 1, 1, 5, 9))
    torch.testing.assert_close(est[..., :-1], (img[..., :-1] + img[..., 1:]) / 2, atol=1e-6, rtol=0)
    # Halfway between the last column and the zero pad.
    torch.testing.assert_close(est[..., -1], img[..., -1] / 2, atol=1e-6, rtol=0)


def test_warp_border_mode_replicates_edge() -> None:
    img = texture(1, 1, 4, 10)
    est = warp_horizontal(img, const(-3.5 / 10, 1, 1, 4, 10), padding_mode="border")
    # Columns 0..3 sample at -3.5..-0.5, clamped to column 0; column 4 samples at 0.5.
    assert torch.equal(est[..., :4], img[..., :1].expand(1, 1, 4, 4))
    torch.testing.assert_close(est[..., 4], (img[..., 0] + img[..., 1]) / 2, atol=1e-6, rtol=0)


def test_warp_offset_is_fraction_of_width_times_w() -> None:
    # A ramp image reads back its sampling column; disp·W (not W-1) columns of shift per unit disparity.
    w = 16
    img = ramp(1, 3, w)[:, :1]
    est = warp_horizontal(img, const(0.25, 1, 1, 3, w))
    torch.testing.assert_close(est[..., :8], img[..., :8] + 4.0, atol=1e-5, rtol=0)


def test_warp_rows_never_mix() -> None:
    # Rows of very different value: any blending with a neighbour row would show up far above 1e-3.
    h, w = 375, 6
    img = (1000.0 * torch.arange(h, dtype=torch.float32)).view(1, 1, h, 1).expand(1, 1, h, w)
    est = warp_horizontal(img, torch.zeros(1, 1, h, w))
    torch.testing.assert_close(est, img, atol=1e-3, rtol=0)


def test_warp_per_pixel_and_per_batch_offsets() -> None:
    # Batch element i, row y is shifted by (i + y % 3) columns.
    b, h, w = 3, 6, 20
    img = texture(b, 2, h, w)
    k = torch.arange(b).view(b, 1, 1, 1) + (torch.arange(h) % 3).view(1, 1, h, 1)
    est = warp_horizontal(img, (k / w).float().expand(b, 1, h, w))
    for i in range(b):
        for y in range(h):
            s = int(k[i, 0, y, 0])
            torch.testing.assert_close(est[i, :, y, : w - s], img[i, :, y, s:], atol=1e-5, rtol=0)


def test_warp_gradient_wrt_disparity() -> None:
    img = texture(2, 3, 8, 16)
    disp = const(0.1, 2, 1, 8, 16).requires_grad_()
    warp_horizontal(img, disp).sum().backward()
    assert disp.grad is not None
    assert torch.isfinite(disp.grad).all() and disp.grad.abs().sum() > 0


# ---------------------------------------------------------------------------------------- depth


def test_disp_to_depth_kitti_hand_value() -> None:
    depth = disp_to_depth(torch.tensor([0.05]), 721.5377, 0.54, 1242, zero_disparity="far")
    torch.testing.assert_close(depth, torch.tensor([721.5377 * 0.54 / (0.05 * 1242)]))
    assert abs(depth.item() - 6.2744) < 1e-3


def test_disp_depth_round_trip_and_per_batch_calibration() -> None:
    disp = torch.rand(2, 1, 4, 5) * 0.3 + 0.01
    focal = torch.tensor([721.5377, 707.0493])
    baseline = torch.tensor([0.54, 0.5327])
    depth = disp_to_depth(disp, focal, baseline, 512, zero_disparity="far")
    torch.testing.assert_close(depth[1], focal[1] * baseline[1] / (disp[1] * 512))
    torch.testing.assert_close(depth_to_disp(depth, focal, baseline, 512), disp)


def test_zero_disparity_and_zero_depth_stay_finite() -> None:
    assert torch.isfinite(disp_to_depth(torch.zeros(3), 700.0, 0.5, 1000, zero_disparity="far")).all()
    assert torch.isfinite(depth_to_disp(torch.zeros(3), 700.0, 0.5, 1000)).all()


def test_zero_disparity_is_no_depth_where_asked_and_the_same_depth_elsewhere() -> None:
    disp = torch.tensor([[0.05, 0.0, -0.01, 1e-7]])
    far = disp_to_depth(disp, 700.0, 0.5, 1000, zero_disparity="far")
    no_depth = disp_to_depth(disp, 700.0, 0.5, 1000, zero_disparity="no_depth")
    torch.testing.assert_close(no_depth, torch.tensor([[far[0, 0].item(), 0.0, 0.0, 700.0 * 0.5 / 1e-4]]))
    torch.testing.assert_close(far[0, 1:3], torch.full((2,), 700.0 * 0.5 / (1e-6 * 1000)))  # the floor
    with pytest.raises(ValueError, match="zero_disparity"):
        disp_to_depth(disp, 700.0, 0.5, 1000, zero_disparity="inf")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------- pose


def random_axis_angle(n: int, max_angle: float, generator: torch.Generator) -> torch.Tensor:
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=generator), dim=-1)
    return axis * torch.rand(n, 1, generator=generator) * max_angle


@pytest.mark.parametrize("max_angle", [1e-3, 0.5, math.pi - 0.1])
def test_pose_round_trips_and_rotation_is_proper(max_angle: float) -> None:
    g = torch.Generator().manual_seed(0)
    vec = torch.cat((torch.randn(64, 3, generator=g), random_axis_angle(64, max_angle, g)), dim=-1)
    mat = pose_vec_to_mat(vec)
    rot = mat[:, :3, :3]
    torch.testing.assert_close(rot @ rot.transpose(1, 2), torch.eye(3).expand(64, 3, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(rot), torch.ones(64), atol=1e-5, rtol=0)
    torch.testing.assert_close(mat[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(64, 4))
    torch.testing.assert_close(mat_to_pose_vec(mat), vec, atol=1e-5, rtol=0)
    torch.testing.assert_close(pose_vec_to_mat(mat_to_pose_vec(mat)), mat, atol=1e-5, rtol=0)


def test_pose_known_rotation_about_y() -> None:
    mat = pose_vec_to_mat(torch.tensor([[1.0, 2.0, 3.0, 0.0, math.pi / 2, 0.0]]))
    expected = torch.tensor(
        [[[0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 2.0], [-1.0, 0.0, 0.0, 3.0], [0.0, 0.0, 0.0, 1.0]]]
    )
    torch.testing.assert_close(mat, expected, atol=1e-6, rtol=0)
    # p_b = R·p_a + t: the forward axis turns into +x, then is translated.
    point = torch.tensor([0.0, 0.0, 1.0, 1.0])
    torch.testing.assert_close(mat[0] @ point, torch.tensor([2.0, 2.0, 3.0, 1.0]), atol=1e-6, rtol=0)


def test_pose_accepts_leading_dims() -> None:
    g = torch.Generator().manual_seed(1)
    vec = torch.cat((torch.randn(2, 3, 3, generator=g), random_axis_angle(6, 1.0, g).view(2, 3, 3)), dim=-1)
    mat = pose_vec_to_mat(vec)
    assert mat.shape == (2, 3, 4, 4)
    torch.testing.assert_close(mat[1, 2], pose_vec_to_mat(vec[1, 2:3])[0])
    torch.testing.assert_close(mat_to_pose_vec(mat), vec, atol=1e-5, rtol=0)


# ----------------------------------------------------------------------------------- intrinsics


def test_scale_intrinsics_corner_origin_hand_values_and_per_batch_factors() -> None:
    K = torch.tensor([[[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]]]).repeat(2, 1, 1)
    out = scale_intrinsics_corner_origin(K, torch.tensor([0.5, 0.25]), 0.4)
    torch.testing.assert_close(
        out[0], torch.tensor([[360.75, 0.0, 304.8], [0.0, 288.6, 69.16], [0.0, 0.0, 1.0]])
    )
    torch.testing.assert_close(out[1, 0], torch.tensor([180.375, 0.0, 152.4]))


def test_pyramid_intrinsics_halves_per_level() -> None:
    K = intrinsics(3)
    levels = pyramid_intrinsics(K, 4)
    assert len(levels) == 4
    torch.testing.assert_close(levels[0], K)
    torch.testing.assert_close(
        levels[3][0], torch.tensor([[7.5, 0.0, 1.5], [0.0, 6.875, 1.0], [0.0, 0.0, 1.0]])
    )


def test_image_pyramid_is_block_average() -> None:
    img = torch.arange(16.0).view(1, 1, 4, 4).repeat(2, 3, 1, 1)
    levels = image_pyramid(img, num_scales=3)
    assert [tuple(t.shape) for t in levels] == [(2, 3, 4, 4), (2, 3, 2, 2), (2, 3, 1, 1)]
    torch.testing.assert_close(levels[1][0, 0], torch.tensor([[2.5, 4.5], [10.5, 12.5]]))
    torch.testing.assert_close(levels[2][0, 0], torch.tensor([[7.5]]))


def test_image_pyramid_equals_average_pooling() -> None:
    img = torch.rand(3, 3, 16, 24, generator=torch.Generator().manual_seed(0))
    levels = image_pyramid(img, num_scales=4)
    for previous, level in itertools.pairwise(levels):
        torch.testing.assert_close(level, torch.nn.functional.avg_pool2d(previous, 2), atol=1e-7, rtol=0)


def test_image_pyramid_rejects_indivisible_size() -> None:
    with pytest.raises(ValueError, match="divisible"):
        image_pyramid(torch.zeros(1, 3, 12, 10), num_scales=3)


# --------------------------------------------------------------------------------- inverse warp


def translation(b: int, tx: float = 0.0, ty: float = 0.0, tz: float = 0.0) -> torch.Tensor:
    return pose_vec_to_mat(torch.tensor([tx, ty, tz, 0.0, 0.0, 0.0]).expand(b, 6))


def test_inverse_warp_identity_pose_for_any_depth() -> None:
    b, h, w = 2, 16, 24
    src = texture(b, 3, h, w)
    depth = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(0)) * 50 + 0.5
    warped, valid = inverse_warp(src, depth, torch.eye(4).expand(b, 4, 4), intrinsics(b))
    torch.testing.assert_close(warped[..., 1:-1, 1:-1], src[..., 1:-1, 1:-1], atol=1e-5, rtol=0)
    assert valid.shape == (b, 1, h, w) and valid.dtype == torch.bool
    assert valid[..., 1:-1, 1:-1].all()


def test_inverse_warp_lateral_translation_gives_analytic_shift() -> None:
    # A fronto-parallel plane at Z moves by fx·tx/Z = 60·0.5/10 = 3 px in the source image.
    b, h, w, shift = 2, 16, 24, 3
    src = texture(b, 3, h, w)
    warped, valid = inverse_warp(src, torch.full((b, 1, h, w), 10.0), translation(b, tx=0.5), intrinsics(b))
    torch.testing.assert_close(warped[..., : w - shift], src[..., shift:], atol=1e-5, rtol=0)
    # Column w-1-shift lands exactly on the last column, where rounding decides; skip it.
    assert valid[..., : w - shift - 1].all()
    assert not valid[..., w - shift :].any()


def test_inverse_warp_forward_translation_scales_radially() -> None:
    # Moving the source camera back by tz = Z halves every offset from the principal point:
    # u' = cx + (u - cx)·Z/(Z + tz).
    b, h, w = 1, 16, 24
    src = ramp(b, h, w)
    warped, valid = inverse_warp(src, torch.full((b, 1, h, w), 2.0), translation(b, tz=2.0), intrinsics(b))
    u, v = 12 + 8, 8 + 4  # (cx + 8, cy + 4)
    torch.testing.assert_close(warped[0, :, v, u], torch.tensor([12.0 + 4.0, 8.0 + 2.0]), atol=1e-4, rtol=0)
    assert valid.all()  # the image shrinks towards the centre: everything stays visible


def test_inverse_warp_rotation_moves_principal_point_by_f_tan() -> None:
    # A point on the optical axis rotated by θ about y projects to u = cx + fx·tan θ.
    b, h, w, theta = 1, 16, 24, 0.05
    rot = pose_vec_to_mat(torch.tensor([[0.0, 0.0, 0.0, 0.0, theta, 0.0]]))
    warped, _ = inverse_warp(ramp(b, h, w), torch.full((b, 1, h, w), 7.0), rot, intrinsics(b))
    expected = torch.tensor([12.0 + 60.0 * math.tan(theta), 8.0])
    torch.testing.assert_close(warped[0, :, 8, 12], expected, atol=1e-4, rtol=0)


def test_inverse_warp_points_behind_camera_are_invalid() -> None:
    # Top half at depth 1 ends up at z = -1 after tz = -2; its central pixels would mirror back into
    # the image, so only the depth test can reject them. The bottom half (z = 8) stays valid at the centre.
    b, h, w = 1, 16, 24
    depth = torch.full((b, 1, h, w), 10.0)
    depth[..., : h // 2, :] = 1.0
    _, valid = inverse_warp(ramp(b, h, w), depth, translation(b, tz=-2.0), intrinsics(b))
    assert not valid[..., : h // 2, :].any()
    assert valid[0, 0, 10, 10:15].all()


def test_inverse_warp_point_at_camera_centre_is_finite_and_invalid() -> None:
    b, h, w = 1, 8, 12
    warped, valid = inverse_warp(
        texture(b, 3, h, w), torch.full((b, 1, h, w), 3.0), translation(b, tz=-3.0), intrinsics(b, cx=6, cy=4)
    )
    assert torch.isfinite(warped).all()
    assert not valid.any()


def test_inverse_warp_per_sample_poses_and_intrinsics() -> None:
    b, h, w = 3, 16, 24
    src = texture(b, 3, h, w)
    poses = pose_vec_to_mat(torch.tensor([[0.5, 0, 0, 0, 0, 0], [0.0, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0]]))
    K = intrinsics(b)
    K[2, 0, 0] = 30.0  # 30·1.0/10 = 3 px, same as element 0
    warped, _ = inverse_warp(src, torch.full((b, 1, h, w), 10.0), poses, K)
    torch.testing.assert_close(warped[0, ..., :-3], src[0, ..., 3:], atol=1e-5, rtol=0)
    torch.testing.assert_close(warped[1, ..., 1:-1, 1:-1], src[1, ..., 1:-1, 1:-1], atol=1e-5, rtol=0)
    torch.testing.assert_close(warped[2, ..., :-3], src[2, ..., 3:], atol=1e-5, rtol=0)


def test_inverse_warp_gradients_reach_depth_and_pose() -> None:
    b, h, w = 2, 8, 12
    depth = torch.full((b, 1, h, w), 5.0, requires_grad=True)
    vec = torch.tensor([[0.1, 0.0, 0.2, 0.0, 0.01, 0.0]] * b, requires_grad=True)
    warped, valid = inverse_warp(texture(b, 3, h, w), depth, pose_vec_to_mat(vec), intrinsics(b, cx=6, cy=4))
    (warped * valid).sum().backward()
    for grad in (depth.grad, vec.grad):
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0


def test_in_view_mask_known_answer() -> None:
    from undemon.geometry import in_view_mask

    # W = 4: -0.5 of the width reads columns -2, -1, 0, 1; +0.5 reads 2, 3, 4, 5.
    left = in_view_mask(torch.full((1, 1, 1, 4), -0.5))
    right = in_view_mask(torch.full((1, 1, 1, 4), 0.5))
    assert left.flatten().tolist() == [0.0, 0.0, 1.0, 1.0]
    assert right.flatten().tolist() == [1.0, 1.0, 0.0, 0.0]
    # Exactly on the last column is still inside (align_corners=True columns).
    assert in_view_mask(torch.full((1, 1, 1, 4), 0.25)).flatten().tolist() == [1.0, 1.0, 1.0, 0.0]

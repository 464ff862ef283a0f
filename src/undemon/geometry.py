"""Camera geometry for stereo and temporal view synthesis.

Conventions (see ``docs/design.md``): disparity is a fraction of the image width, camera frame x right,
y down, z forward, pose vector ``[tx, ty, tz, rx, ry, rz]`` (metres + axis-angle radians) and ``T_{a→b}``
maps homogeneous points from camera-a to camera-b coordinates. Pixel coordinates are column/row indices,
pixel ``(u, v)`` is the centre of column ``u`` and row ``v``; every ``grid_sample`` call normalises them
with ``2u/(W-1) - 1`` and ``align_corners=True`` so that integer coordinates hit pixel centres exactly.

Everything here is batch-agnostic (no tensor is built for a fixed batch size) and device/dtype-agnostic.
"""

from __future__ import annotations

from typing import Literal, get_args

import torch
import torch.nn.functional as F
from kornia.geometry import create_meshgrid
from kornia.geometry.conversions import axis_angle_to_rotation_matrix, rotation_matrix_to_axis_angle
from torch import Tensor

__all__ = [
    "PaddingMode",
    "ZeroDisparity",
    "depth_to_disp",
    "disp_to_depth",
    "image_pyramid",
    "in_view_mask",
    "inverse_warp",
    "mat_to_pose_vec",
    "pose_vec_to_mat",
    "pyramid_intrinsics",
    "scale_intrinsics_corner_origin",
    "warp_horizontal",
]

PaddingMode = Literal["zeros", "border"]
#: What a zero (or negative) disparity becomes in :func:`disp_to_depth`.
ZeroDisparity = Literal["far", "no_depth"]
"""Out-of-image behaviour of `warp_horizontal` (the ``grid_sample`` padding modes it maps to)."""


def warp_horizontal(img: Tensor, disp: Tensor, padding_mode: PaddingMode = "zeros") -> Tensor:
    """Sample ``img`` along its rows at column ``x + disp·W`` (monodepth's 1-D bilinear sampler).

    Output pixel ``(x, y)`` is the linear interpolation of row ``y`` of ``img`` at column
    ``x + disp[..., y, x]·W``; the offset is a fraction of the width multiplied by ``W`` (not ``W - 1``).
    Rows never mix: each row is sampled as its own height-1 image, so the result is exact in ``y`` for
    any ``H`` (a 2-D grid would blend a ~1e-5 fraction of the next row through the float32
    normalisation round trip).

    Stereo use: left estimate ``warp_horizontal(right, -disp_left)``, right estimate
    ``warp_horizontal(left, disp_right)``.

    Args:
        img: ``B,C,H,W`` image or feature map, ``W >= 2``.
        disp: ``B,1,H,W`` horizontal offset as a fraction of the width (broadcast over channels).
        padding_mode: ``"zeros"`` = monodepth ``wrap_mode='border'``: the image is surrounded by zeros,
            so samples between ``-1`` and ``0`` (or ``W-1`` and ``W``) ramp linearly to 0 and samples
            further out read 0. ``"border"`` = monodepth ``wrap_mode='edge'``: columns are clamped to
            ``[0, W-1]``, i.e. the edge column is replicated.

    Returns:
        ``B,C,H,W`` warped image.
    """
    b, c, h, w = img.shape
    # B,C,H,W -> (B·H),C,1,W: one height-1 image per row, sampled with its own 1-row grid.
    rows = img.permute(0, 2, 1, 3).reshape(b * h, c, 1, w)
    columns = torch.arange(w, device=img.device, dtype=img.dtype)
    x = columns + disp.reshape(b * h, 1, w) * w
    grid_x = x * (2.0 / (w - 1)) - 1.0
    # y = 0 on a height-1 input unnormalises to row 0 exactly with align_corners=True.
    grid = torch.stack((grid_x, torch.zeros_like(grid_x)), dim=-1)  # (B·H),1,W,2
    out = F.grid_sample(rows, grid, mode="bilinear", padding_mode=padding_mode, align_corners=True)
    return out.reshape(b, h, c, w).permute(0, 2, 1, 3)


def in_view_mask(disp: Tensor) -> Tensor:
    """Where `warp_horizontal` with this disparity samples inside the image: ``B,1,H,W`` float 0/1.

    Pixel ``x`` reads column ``x + disp·W``, which must lie in ``[0, W-1]`` (``align_corners=True``
    columns), so with ``-d_l`` the left view's leftmost ``d_l·W`` columns and with ``+d_r`` the right
    view's rightmost columns fall out.

    Args:
        disp: ``B,1,H,W`` signed disparity, fraction of the width, as passed to `warp_horizontal`.
    """
    w = disp.shape[-1]
    x = torch.arange(w, device=disp.device, dtype=disp.dtype) + disp * w
    return ((x >= 0) & (x <= w - 1)).to(disp.dtype)


def _per_batch(value: Tensor | float, like: Tensor) -> Tensor | float:
    """Reshape a per-sample ``B`` tensor so it broadcasts against ``like`` (``B,...``); scalars pass."""
    if isinstance(value, Tensor) and value.ndim == 1:
        return value.to(like.dtype).reshape(-1, *([1] * (like.ndim - 1)))
    return value


def _stereo_reciprocal(
    x: Tensor, focal_px: Tensor | float, baseline: Tensor | float, width: int, min_value: float
) -> Tensor:
    """``f·B / (x·W)``, the involution that maps disparity (fraction of width) to depth and back."""
    f = _per_batch(focal_px, x)
    bl = _per_batch(baseline, x)
    return f * bl / (x.clamp_min(min_value) * width)


#: The disparity floor of ``zero_disparity="far"`` (fraction of the width).
MIN_DISP = 1e-6


def disp_to_depth(
    disp: Tensor,
    focal_px: Tensor | float,
    baseline: Tensor | float,
    width: int,
    *,
    zero_disparity: ZeroDisparity,
) -> Tensor:
    """Metric depth from a disparity given as a fraction of the width: ``depth = f·B / (disp·W)``.

    ``focal_px`` and ``width`` must refer to the same resolution (only ``f/W`` matters, so the result
    does not depend on the resolution the disparity was predicted at).

    Args:
        disp: ``B,...`` disparity (fraction of width), e.g. ``B,1,H,W``.
        focal_px: horizontal focal length in pixels, scalar or shape ``B``.
        baseline: stereo baseline in metres, scalar or shape ``B``.
        width: image width in pixels that ``focal_px`` refers to.
        zero_disparity: what a disparity ``<= 0`` gives (no match, or a saturated sigmoid: ``0.3·sigmoid``
            is exactly 0 in float32 for logits below about -100):

            * ``far`` (training): disparities are clamped to at least :data:`MIN_DISP` before dividing,
              so the depth stays finite (``inf`` would give ``inf·0 = NaN`` in back-projection); the cap
              ``f·B/(1e-6·W)`` (~3e5 m on KITTI) lies far beyond any evaluation range, so it never
              changes a meaningful value.
            * ``no_depth`` (evaluation, prediction): depth 0, KITTI's "no depth" (and MD1's Eigen path),
              which a metric's clamp lifts to ``min_depth``, counting it as a maximal error rather than
              hiding it.

    Returns:
        Depth in metres, same shape as ``disp``.
    """
    if zero_disparity == "far":
        return _stereo_reciprocal(disp, focal_px, baseline, width, MIN_DISP)
    if zero_disparity != "no_depth":
        raise ValueError(f"zero_disparity must be one of {get_args(ZeroDisparity)}, got {zero_disparity!r}")
    depth = _stereo_reciprocal(disp, focal_px, baseline, width, 0.0)
    return torch.where(torch.isfinite(depth) & (disp > 0), depth, torch.zeros_like(depth))


def depth_to_disp(
    depth: Tensor,
    focal_px: Tensor | float,
    baseline: Tensor | float,
    width: int,
    min_depth: float = 1e-6,
) -> Tensor:
    """Inverse of `disp_to_depth`: ``disp = f·B / (depth·W)`` as a fraction of the width.

    Args:
        depth: ``B,...`` metric depth.
        focal_px, baseline, width: as in `disp_to_depth`.
        min_depth: depth is clamped to at least this (metres) so that depth 0 (KITTI's "no ground
            truth" marker) gives a large finite disparity instead of ``inf``; such pixels must still be
            masked by the caller.

    Returns:
        Disparity as a fraction of the width, same shape as ``depth``.
    """
    return _stereo_reciprocal(depth, focal_px, baseline, width, min_depth)


def pose_vec_to_mat(vec: Tensor) -> Tensor:
    """Rigid transform from a pose vector ``[tx, ty, tz, rx, ry, rz]`` (translation + axis-angle).

    ``T = [[R(r), t], [0, 0, 0, 1]]`` with ``R`` the Rodrigues rotation of the axis-angle ``r``,
    so ``p_b = R·p_a + t`` (rotation first, then translation).

    Args:
        vec: ``...,6`` pose vectors (any leading dims, e.g. ``B,6`` or ``B,N,6``).

    Returns:
        ``...,4,4`` homogeneous transforms.
    """
    rot = axis_angle_to_rotation_matrix(vec[..., 3:])  # ...,3,3
    upper = torch.cat((rot, vec[..., :3, None]), dim=-1)  # ...,3,4
    bottom = torch.zeros_like(upper[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat((upper, bottom), dim=-2)


def mat_to_pose_vec(mat: Tensor) -> Tensor:
    """Inverse of `pose_vec_to_mat`: ``...,4,4`` rigid transforms -> ``...,6`` ``[t, axis-angle]``.

    The axis-angle has norm in ``[0, π]``; rotations by exactly π are ambiguous in sign.
    """
    rot = rotation_matrix_to_axis_angle(mat[..., :3, :3].contiguous())
    return torch.cat((mat[..., :3, 3], rot), dim=-1)


def scale_intrinsics_corner_origin(K: Tensor, sx: Tensor | float, sy: Tensor | float) -> Tensor:
    """Intrinsics of an image resized by ``sx`` horizontally and ``sy`` vertically.

    Uses the plain product ``K' = diag(sx, sy, 1)·K`` (``fx·sx, cx·sx, fy·sy, cy·sy``), the convention of
    monodepth, SfMLearner and UnDEMoN v1 (their ``_cam.txt`` files): it treats pixel coordinates as if
    the origin were the image corner. The exact rescale for a resize that maps pixel centres
    (``align_corners=False``) would be ``cx' = (cx + 0.5)·sx - 0.5``; the difference,
    ``0.5·(sx - 1)`` px (-0.25 px at each 2x pyramid level), is kept for compatibility with the
    published pipelines and their numbers.

    Args:
        K: ``B,3,3`` intrinsics.
        sx, sy: scale factors, scalars or shape ``B``.

    Returns:
        ``B,3,3`` scaled intrinsics.
    """
    ones = torch.ones_like(K[..., 0, 0])
    scale = torch.stack((ones * sx, ones * sy, ones), dim=-1)  # B,3
    return K * scale[..., :, None]


def pyramid_intrinsics(K: Tensor, num_scales: int) -> list[Tensor]:
    """``[K, K/2, K/4, ...]``: `scale_intrinsics_corner_origin` by ``1/2^s`` for ``s = 0 … num_scales-1``.

    Args:
        K: ``B,3,3`` intrinsics at full (scale 0) resolution.

    Returns:
        ``num_scales`` tensors ``B,3,3``, finest first, matching `image_pyramid`.
    """
    return [scale_intrinsics_corner_origin(K, 0.5**s, 0.5**s) for s in range(num_scales)]


def image_pyramid(img: Tensor, num_scales: int = 4) -> list[Tensor]:
    """Area-downsampled pyramid ``[img, img/2, img/4, ...]``, finest first.

    Each level averages 2x2 blocks of the previous one, which equals monodepth's AREA resize to
    ``H/2^s, W/2^s`` when the sizes divide (area resizing has no ``align_corners`` choice).

    Args:
        img: ``B,C,H,W`` with ``H`` and ``W`` divisible by ``2^(num_scales-1)``.
        num_scales: number of levels (>= 1).

    Returns:
        ``num_scales`` tensors ``B,C,H/2^s,W/2^s``.

    Raises:
        ValueError: if the size does not divide, since the levels would then not match the network
            outputs at ``H/2^s``.
    """
    factor = 2 ** (num_scales - 1)
    h, w = img.shape[-2:]
    if num_scales < 1 or h % factor or w % factor:
        raise ValueError(f"image_pyramid: size {h}x{w} must be divisible by 2^(num_scales-1) = {factor}")
    levels = [img]
    for _ in range(num_scales - 1):
        x = levels[-1]
        # The four strided views summed: equal to avg_pool2d(x, 2), and faster on CPU.
        even, odd = x[..., 0::2, :], x[..., 1::2, :]
        levels.append(0.25 * (even[..., 0::2] + even[..., 1::2] + odd[..., 0::2] + odd[..., 1::2]))
    return levels


def _pixel_grid(height: int, width: int, like: Tensor) -> Tensor:
    """Homogeneous pixel coordinates ``[u, v, 1]`` of every pixel, row-major: ``1,3,H·W``."""
    uv = create_meshgrid(height, width, normalized_coordinates=False, device=like.device, dtype=like.dtype)
    uv = uv.reshape(1, height * width, 2).transpose(1, 2)  # 1,2,H·W
    return torch.cat((uv, torch.ones_like(uv[:, :1])), dim=1)


def inverse_warp(
    src: Tensor, tgt_depth: Tensor, T_tgt_to_src: Tensor, K: Tensor, min_z: float = 1e-3
) -> tuple[Tensor, Tensor]:
    """Synthesise the target view by sampling ``src`` where each target pixel lands in the source camera.

    Target pixel ``p = [u, v, 1]`` with depth ``z`` back-projects to ``z·K⁻¹p``, moves to the source
    camera by ``T_{tgt→src} = [R | t]`` and projects with ``K``: ``q ~ K·R·K⁻¹·p·z + K·t``. ``src`` is
    sampled bilinearly at ``q`` (zeros outside, ``align_corners=True`` pixel normalisation as in
    `warp_horizontal`).

    Args:
        src: ``B,C,H,W`` source image.
        tgt_depth: ``B,1,H,W`` metric depth of the target view.
        T_tgt_to_src: ``B,4,4`` target-to-source transform.
        K: ``B,3,3`` intrinsics at this resolution (same camera for both views).
        min_z: a projected point must have source-camera depth ``z > min_z`` (metres) to be valid;
            ``|z|`` is also kept ``>= min_z`` in the perspective division so points at the camera
            centre give finite (masked) coordinates instead of ``inf``/NaN.

    Returns:
        ``(warped, valid)``: ``warped`` ``B,C,H,W``; ``valid`` ``B,1,H,W`` bool, true where the point is
        in front of the source camera and projects inside ``[0, W-1] x [0, H-1]``. ``warped`` is
        meaningless where ``valid`` is false and must be masked by the loss.
    """
    b, _, h, w = src.shape
    rot = T_tgt_to_src[:, :3, :3]
    trans = T_tgt_to_src[:, :3, 3:]
    # Folding back-projection, rotation and projection into one 3x3 per sample (K·R·K⁻¹) costs a
    # single B,3,3 x 3,HW product instead of three.
    homography = K @ rot @ torch.linalg.inv(K)
    pix = _pixel_grid(h, w, src)
    proj = (homography @ pix) * tgt_depth.reshape(b, 1, h * w) + K @ trans  # B,3,H·W
    z = proj[:, 2:3]
    # Divide by the true z, only keeping it away from 0 so coordinates stay finite: points behind the
    # camera then mirror through the pinhole exactly as the projection formula says, and it is the
    # depth test in `valid`, not the image bounds, that rejects them.
    uv = proj[:, :2] / torch.where(z.abs() < min_z, torch.full_like(z, min_z), z)
    u, v = uv[:, 0], uv[:, 1]
    valid = (z[:, 0] > min_z) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    grid = torch.stack((u * (2.0 / (w - 1)) - 1.0, v * (2.0 / (h - 1)) - 1.0), dim=-1)
    warped = F.grid_sample(
        src, grid.reshape(b, h, w, 2), mode="bilinear", padding_mode="zeros", align_corners=True
    )
    return warped, valid.reshape(b, 1, h, w)


def backproject(depth: Tensor, K: Tensor) -> Tensor:
    """Camera-frame points ``z·K⁻¹·[u, v, 1]`` of every pixel (x right, y down, z forward, metres).

    Args:
        depth: ``B,1,H,W`` metric depth.
        K: ``B,3,3`` intrinsics at ``H,W``.

    Returns:
        ``B,3,H,W`` points; a pixel of depth 0 gives the origin.
    """
    b, _, h, w = depth.shape
    rays = torch.linalg.inv(K.to(depth.dtype)) @ _pixel_grid(h, w, depth)  # B,3,H·W
    return (rays * depth.reshape(b, 1, h * w)).reshape(b, 3, h, w)

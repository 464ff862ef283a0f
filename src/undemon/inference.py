"""Running a trained DispNet: disparity prediction (with monodepth's flip post-processing), the device,
and disparity -> metric depth. One implementation for validation during training, ``eval.py`` and
``predict.py``, so the three give the same numbers for the same checkpoint.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from undemon.errors import ConfigError
from undemon.geometry import disp_to_depth

DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")


def resolve_device(device: str, key: str = "device") -> torch.device:
    """``auto`` -> CUDA when available, else the CPU; ``cuda`` without a GPU is a ConfigError naming
    ``key``."""
    if device not in DEVICES:
        raise ConfigError(key, f"expected one of {', '.join(DEVICES)}, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError(key, "cuda was requested but no CUDA device is available")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def predict_disparity(
    dispnet: nn.Module, images: Tensor, post_process: bool = False, disp: Tensor | None = None
) -> Tensor:
    """Left disparity of the finest scale, ``B,3,h,w`` images -> ``B,h,w`` (fraction of the width).

    With ``post_process``, monodepth's flip averaging (:func:`post_process_disparity`) with a second pass
    on the mirrored images. ``disp`` is the plain prediction when the caller already has it (validation
    needs the full output for its reconstructions). No gradient mode is set here: callers decide.
    """
    if disp is None:
        disp = dispnet(images)[0][:, 0]
    if not post_process:
        return disp
    # The mirrored images' *left* disparity, flipped back inside post_process_disparity.
    return post_process_disparity(disp, dispnet(images.flip(-1))[0][:, 0])


def resize_disparity(disp: Tensor, gt_shape: tuple[int, int]) -> Tensor:
    """Bilinear resize of a disparity map ``[h, w]`` to ``gt_shape = (H, W)``, values unchanged.

    ``align_corners=False`` is what cv2's ``INTER_LINEAR`` (used by the reference) computes: pixel centres
    at half-integers. No antialiasing, like cv2.
    """
    return F.interpolate(disp[None, None], size=gt_shape, mode="bilinear", align_corners=False)[0, 0]


def disparity_to_depth(
    disp: Tensor, focal_px: Tensor | float, baseline: Tensor | float, width: int
) -> Tensor:
    """Metric depth ``f·B / (disp·W)`` from a disparity (fraction of the width), 0 where the disparity is 0.

    :func:`undemon.geometry.disp_to_depth` without its floor: a zero disparity (no match, or a saturated
    sigmoid) gives depth 0 = "no depth" (KITTI's convention, and MD1's Eigen path), which a metric's clamp
    then lifts to ``min_depth``, counting it as a maximal error rather than hiding it.

    Args:
        disp: ``B,...`` (or ``H,W``) disparity as a fraction of the width.
        focal_px: focal length in pixels at width ``width`` (scalar or ``B``); only ``focal_px / width``
            matters.
        baseline: metres (scalar or ``B``).
        width: the image width ``focal_px`` refers to.
    """
    depth = disp_to_depth(disp, focal_px, baseline, width, min_disp=0.0)
    return torch.where(torch.isfinite(depth) & (disp > 0), depth, torch.zeros_like(depth))


def disparity_to_depth_at_gt(
    disp: Tensor, gt_shape: tuple[int, int], focal: float | Tensor, baseline: float | Tensor
) -> Tensor:
    """Depth ``[H, W]`` in metres at GT resolution from a disparity predicted at model resolution.

    Args:
        disp: ``[h, w]`` left disparity as a fraction of the image width (model resolution).
        gt_shape: ``(H, W)`` of the ground truth.
        focal: focal length in pixels at GT resolution (``P_rect_02[0, 0]``).
        baseline: stereo baseline in metres.

    The *disparity* is resized (not the depth), then turned into GT pixels by the GT width
    (docs/evaluation_protocol.md §1.4); a zero disparity gives depth 0 (:func:`disparity_to_depth`).
    """
    return disparity_to_depth(resize_disparity(disp, gt_shape), focal, baseline, gt_shape[1])


def post_process_disparity(disp: Tensor, disp_of_flipped_input: Tensor) -> Tensor:
    """MD1 flip post-processing (docs/evaluation_protocol.md §1.8) at model resolution.

    Args:
        disp: ``[B, H, W]`` left disparity predicted on the input images.
        disp_of_flipped_input: ``[B, H, W]`` left disparity predicted on the horizontally flipped input
            images, **as the network returned it** (not flipped back: this function flips it back).

    Returns:
        ``[B, H, W]``: the flipped-back prediction in the left 5 % of columns, the original in the right
        5 %, the plain average in the middle, with 5 %-wide linear blends between them. The image borders
        are where one of the two predictions has no stereo evidence (the occluded strip), so each side
        takes the prediction whose view saw it.
    """
    if disp.shape != disp_of_flipped_input.shape or disp.dim() != 3:
        raise ValueError(
            f"expected two [B, H, W] tensors, got {tuple(disp.shape)}"
            f" and {tuple(disp_of_flipped_input.shape)}"
        )
    flipped_back = disp_of_flipped_input.flip(-1)
    mean = 0.5 * (disp + flipped_back)
    x = torch.linspace(0.0, 1.0, disp.shape[-1], dtype=torch.float64, device=disp.device)
    left_ramp = (1.0 - (20.0 * (x - 0.05)).clamp(0.0, 1.0)).to(disp.dtype)
    right_ramp = left_ramp.flip(0)
    return right_ramp * disp + left_ramp * flipped_back + (1.0 - left_ramp - right_ramp) * mean

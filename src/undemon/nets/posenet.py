"""PoseNet: relative 6-DoF camera motion from a target frame to each source frame of a snippet."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from undemon.nets.layers import SIZE_MULTIPLE, check_image_input, conv_relu, init_weights, normalize_image

#: (out_channels, kernel) of conv1…conv7 in the paper's PoseNet table; all stride 2, ReLU.
POSE_CONVS: tuple[tuple[int, int], ...] = (
    (16, 7),
    (32, 5),
    (64, 3),
    (128, 3),
    (256, 3),
    (256, 3),
    (512, 3),
)
FC_CHANNELS = 512


def conv_output_size(size: int, kernel: int, stride: int, padding: int) -> int:
    """Output length of a convolution along one axis (PyTorch arithmetic, floor division)."""
    return (size + 2 * padding - kernel) // stride + 1


def encoder_output_size(height: int, width: int) -> tuple[int, int]:
    """Spatial size after conv1…conv7 for a ``height x width`` input.

    With 'same' padding each stride-2 layer maps ``n -> ceil(n / 2)``, so a 256x512 input gives the
    table's ``H/128 x W/128 = 2x4``, and 64x128 gives ``1x1`` (not 0.5x1).
    """
    for _, kernel in POSE_CONVS:
        height = conv_output_size(height, kernel, 2, kernel // 2)
        width = conv_output_size(width, kernel, 2, kernel // 2)
    return height, width


class PoseNet(nn.Module):
    """The paper's PoseNet (appendix table): 7 stride-2 convs, FC 512, and linear heads ``t`` and ``r``.

    ``forward(x: B,3n,H,W)`` takes the channel concatenation ``[target, source_1, …, source_{n-1}]``
    (docs/design.md) at the configured ``height x width`` and returns ``B,n-1,6``: row ``i`` is the pose
    vector ``[tx, ty, tz, rx, ry, rz]`` of ``T_{target→source_i}``, translation in metres (metric because
    training is stereo-supervised) and rotation as an **axis-angle** vector in radians (direction = axis,
    norm = angle), the project-wide convention of docs/design.md; UnDEMoN v1 used Euler angles, which agree
    with axis-angle to first order for the small inter-frame rotations of driving sequences.

    The FC input is ``h7·w7·512`` where ``h7 x w7`` is the conv7 output size computed with the conv
    arithmetic (:func:`encoder_output_size`); it equals the table's ``H/128·W/128·512`` when ``H, W`` are
    multiples of 128, e.g. 4096 at 256x512 (4,281,484 parameters with ``n = 3``).

    The snippet enters centred (:func:`~undemon.nets.layers.normalize_image`); weights are He-normal
    before ReLUs, Xavier-uniform in ``t`` and ``r`` (:func:`~undemon.nets.layers.init_weights`). Raw head
    outputs are multiplied by ``pose_scale`` (UnDEMoN v1 / SfMLearner: 0.1): initialised so, the raw
    outputs are O(1), i.e. metres and radians far larger than inter-frame motion
    (≈ 1 m, ≈ 0.01 rad); the scale starts training near the identity motion, where the inverse warp gives
    a meaningful photometric gradient. ReLU follows every layer except ``t`` and ``r``.

    Args:
        num_frames: snippet length ``n >= 2`` (target plus ``n - 1`` sources).
        height, width: input size, multiples of 32 (the FC size depends on it).
        pose_scale: factor applied to the raw ``t`` and ``r`` outputs.
    """

    def __init__(self, num_frames: int, height: int, width: int, pose_scale: float = 0.1) -> None:
        super().__init__()
        if num_frames < 2:
            raise ValueError(f"PoseNet needs num_frames >= 2 (a target and a source), got {num_frames}")
        if height <= 0 or width <= 0 or height % SIZE_MULTIPLE != 0 or width % SIZE_MULTIPLE != 0:
            raise ValueError(
                f"PoseNet needs height and width positive and divisible by {SIZE_MULTIPLE}, "
                f"got {height}x{width} (HxW)"
            )
        self.num_frames = num_frames
        self.num_sources = num_frames - 1
        self.height = height
        self.width = width
        self.pose_scale = float(pose_scale)
        self.size_multiple = SIZE_MULTIPLE  # an attribute, not a global, so torch.jit.script can read it

        layers: list[nn.Module] = []
        in_channels = 3 * num_frames
        for out_channels, kernel in POSE_CONVS:
            layers.append(conv_relu(in_channels, out_channels, kernel, 2))
            in_channels = out_channels
        self.encoder = nn.Sequential(*layers)
        out_h, out_w = encoder_output_size(height, width)
        self.fc = nn.Sequential(nn.Linear(out_h * out_w * in_channels, FC_CHANNELS), nn.ReLU())
        self.t = nn.Linear(FC_CHANNELS, self.num_sources * 3)
        self.r = nn.Linear(FC_CHANNELS, self.num_sources * 3)
        init_weights(self)

    def forward(self, x: Tensor) -> Tensor:
        """``B,3n,H,W`` -> ``B,n-1,6`` pose vectors ``[t | axis-angle r]`` of target→source_i."""
        check_image_input(x, 3 * self.num_frames, self.size_multiple, "PoseNet")
        if x.shape[2] != self.height or x.shape[3] != self.width:
            raise ValueError(
                f"PoseNet was built for {self.height}x{self.width} inputs (its FC size depends on it), "
                f"got {x.shape[2]}x{x.shape[3]}"
            )
        features = self.fc(torch.flatten(self.encoder(normalize_image(x)), start_dim=1))  # B,512
        translation = torch.unflatten(self.t(features), 1, (self.num_sources, 3))  # B,n-1,3
        rotation = torch.unflatten(self.r(features), 1, (self.num_sources, 3))  # B,n-1,3
        return self.pose_scale * torch.cat((translation, rotation), dim=2)

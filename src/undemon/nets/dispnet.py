"""DispNet: left and right disparity at four scales from one monocular image."""

from __future__ import annotations

import math

import torch
from torch import nn

from undemon.nets.layers import EncoderDecoder, ScaledSigmoid


class DispNet(EncoderDecoder):
    """The paper's DispNet (appendix table), 8,003,016 parameters.

    ``forward(x: B,3,H,W)`` (``H, W`` multiples of 32, values in [0, 1]) returns
    ``(disp1: B,2,H,W, disp2: B,2,H/2,W/2, disp3: B,2,H/4,W/4, disp4: B,2,H/8,W/8)``, finest first.
    Channel 0 is the left disparity ``d_l``, channel 1 the right disparity ``d_r``, both
    ``max_disp·sigmoid(·)`` as a fraction of the image width (docs/design.md).

    How the table's gaps and inconsistencies are resolved:

    - *upconv2 "out 3"*: a typo for scale 2 (a stride-2 layer from scale 4 gives scale 2, and iconv2
      consumes it at scale 2 with conv1b).
    - *upconv4 input "inconv5"*: read as iconv5, the only layer of that name.
    - *upconv kind*: 3x3 stride-2 transposed convolution (the table gives a 3x3 kernel with stride 2,
      which only a transposed conv realises directly; it is also what the SfMLearner / UnDEMoN v1 code the
      table derives from uses). Nearest-upsample + conv would have the same parameter count.
    - *disp\\* upsampling*: bilinear with ``align_corners=False``, as in UnDEMoN v1 (monodepth used nearest).
    - *iconv1 "18" input*: upconv1 (16) + disp2* (2), i.e. no skip from the input image.
    - *parameter count*: the table sums to 8,003,016 (≈ 8.0M, matching "8 Million parameters" in the
      text). The "about 19 million parameters" stated in the experiments section is the whole training
      model, DispNet + DISNet (8.01M) + PoseNet (≈ 4.3M at 256x512), not DispNet.
    - *output range*: exactly ``max_disp·sigmoid`` without v1's additive 1e-5 floor; the open interval
      ``(0, max_disp)`` already keeps depth finite.

    The image enters centred (:func:`undemon.nets.layers.normalize_image`); weights are He-normal before
    ReLUs and Xavier-uniform in the heads, biases zero (:func:`undemon.nets.layers.init_weights`).

    Args:
        max_disp: upper bound of the disparity, as a fraction of the width (the paper's 30 %).
        init_disp: if given, the output biases are set to ``logit(init_disp / max_disp)`` so that the
            untrained network predicts ≈ ``init_disp`` everywhere. With zero biases it starts at
            ``max_disp / 2`` (15 % of the width), far beyond the few-percent disparities of the small
            synthetic scenes; there, most warped pixels land on the wrong texture or outside the image and
            the bilinear sampler's gradient, which only sees 2 neighbouring columns, points nowhere useful.
            Starting near the scene's typical disparity (≈ 0.03) keeps the photometric gradient informative.
    """

    def __init__(self, max_disp: float = 0.3, init_disp: float | None = None) -> None:
        super().__init__(
            in_channels=3, out_channels=2, output_activation=ScaledSigmoid(max_disp), normalize_input=True
        )
        self.max_disp = float(max_disp)
        if init_disp is not None:
            self._init_output_bias(init_disp)

    @torch.no_grad()
    def _init_output_bias(self, init_disp: float) -> None:
        """Set every head's bias to the sigmoid pre-image of ``init_disp / max_disp``."""
        if not 0.0 < init_disp < self.max_disp:
            raise ValueError(f"init_disp must lie in (0, max_disp={self.max_disp}), got {init_disp}")
        fraction = init_disp / self.max_disp
        bias = math.log(fraction / (1.0 - fraction))
        for head in self.heads():
            assert head.bias is not None  # the heads are built with biases; narrows the type for mypy
            nn.init.constant_(head.bias, bias)

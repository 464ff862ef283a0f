"""DISNet: the deep image sampler that predicts the opposite stereo view from an image and a disparity."""

from __future__ import annotations

from torch import nn

from undemon.nets.layers import EncoderDecoder


class DISNet(EncoderDecoder):
    """Deep Image Sampler: DispNet's encoder-decoder with a 4-channel input and 3-channel linear heads.

    The paper: DISNet "is also similar to the DispNet except the output layers", which "have 3-channels
    for R, G, B" and "no activation functions". So the layers are those of :class:`DispNet`, except
    conv1 takes 4 channels and the upsampled coarser prediction concatenated into iconv3 / iconv2 / iconv1
    now has 3 channels (inputs 64+64+3, 32+32+3, 16+3). 8,007,756 parameters; weights as DispNet's (He
    before ReLUs, Xavier in the heads), biases zero; the input is not normalised (its 4th channel is a
    disparity, not an image).

    ``forward(x: B,4,H,W)`` takes the source image (channels 0-2, in [0, 1]) concatenated with the
    disparity that maps it to the other view (channel 3, fraction of width, e.g. ``d_r`` for a left
    image), ``H, W`` multiples of 32, and returns the predicted opposite view
    ``(img1: B,3,H,W, img2: B,3,H/2,W/2, img3: B,3,H/4,W/4, img4: B,3,H/8,W/8)``, finest first, unbounded
    (no output activation, as in the paper).
    """

    def __init__(self) -> None:
        super().__init__(in_channels=4, out_channels=3, output_activation=nn.Identity())

"""Building blocks shared by the three networks, and the encoder-decoder used by DispNet and DISNet.

The paper's DispNet table (appendix) fixes every layer; DISNet is "similar to the DispNet except the
output layers", so both are an :class:`EncoderDecoder` that differs only in its input channels, output
channels and output activation.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: Total downsampling of the encoder (conv1…conv5 are five stride-2 layers): H and W must be multiples.
SIZE_MULTIPLE = 32
#: Images in [0, 1] enter DispNet and PoseNet as ``(x - IMAGE_MEAN) / IMAGE_STD`` (monodepth2's ImageNet
#: statistics): centred inputs, so the first layer's ReLUs see the image's structure rather than its mean
#: brightness (docs/results.md §8, why training from some seeds collapsed).
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225


def conv_relu(in_channels: int, out_channels: int, kernel_size: int, stride: int) -> nn.Sequential:
    """Convolution with 'same' padding followed by ReLU.

    Padding ``k // 2`` (odd ``k``) keeps the size at stride 1 and halves an even size exactly at stride 2,
    so the decoder's skip connections line up without cropping.
    Shapes: ``B,in_channels,H,W -> B,out_channels,H/stride,W/stride``.
    """
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=kernel_size // 2),
        nn.ReLU(inplace=True),
    )


def upconv_relu(in_channels: int, out_channels: int) -> nn.Sequential:
    """3x3 stride-2 transposed convolution followed by ReLU; doubles the resolution exactly.

    ``padding=1, output_padding=1`` gives ``out = 2·in`` (``(in-1)·2 - 2 + 3 + 1``) and makes it the
    exact transpose of the encoder's 3x3 stride-2 'same' convolution. Same kernel, stride and output size
    as the TensorFlow ``conv2d_transpose(..., padding='SAME')`` decoders of SfMLearner / UnDEMoN v1 that
    the paper's table descends from (TF's asymmetric SAME padding shifts the fine-resolution grid by one
    pixel, which is immaterial for a learned layer).
    Shapes: ``B,in_channels,H,W -> B,out_channels,2H,2W``.
    """
    return nn.Sequential(
        nn.ConvTranspose2d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1),
        nn.ReLU(inplace=True),
    )


def upsample2x(x: Tensor) -> Tensor:
    """Bilinear x2 upsampling of a coarse prediction (the table's ``*``), as in UnDEMoN v1.

    ``align_corners=False`` treats pixels as areas, so the upsampled map stays aligned with the
    finer feature maps produced by the stride-2 layers. Shapes: ``B,C,H,W -> B,C,2H,2W``.
    """
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)


def check_image_input(x: Tensor, channels: int, multiple: int, net: str) -> None:
    """Raise ``ValueError`` naming the offending shape unless ``x`` is ``B,channels,H,W`` with
    ``H`` and ``W`` multiples of ``multiple``.

    Skipped while tracing (``torch.jit.trace`` / ONNX export): a traced graph cannot keep Python
    control flow, so the check would only be frozen into a constant and warn.
    """
    if torch.jit.is_tracing():
        return
    if x.dim() != 4 or x.shape[1] != channels:
        raise ValueError(f"{net} expects a B,{channels},H,W tensor, got shape {list(x.shape)}")
    height, width = x.shape[2], x.shape[3]
    if height % multiple != 0 or width % multiple != 0:
        raise ValueError(
            f"{net} needs H and W divisible by {multiple}, got input size {height}x{width} (HxW)"
        )


def normalize_image(x: Tensor, mean: float = IMAGE_MEAN, std: float = IMAGE_STD) -> Tensor:
    """``(x - mean) / std`` for images in [0, 1]. Shapes: any -> same. (The constants are default
    arguments so that TorchScript, which reads no module globals, compiles the nets.)"""
    return (x - mean) * (1.0 / std)


def init_weights(module: nn.Module) -> None:
    """He (Kaiming) normal weights for the layers a ReLU follows, Xavier-uniform for the others (the
    prediction heads), zero biases.

    He initialisation keeps the activations' variance through a ReLU network; with Xavier, the TF-slim
    default of the SfMLearner / monodepth / UnDEMoN v1 lineage, it halves per layer and DispNet's encoder
    output starts ~100x weaker than its input, nearly independent of the image (docs/results.md §8).
    Xavier on the heads keeps the sigmoid outputs away from saturation at the start of training.
    """
    activated = {
        id(block[0])
        for block in module.modules()
        if isinstance(block, nn.Sequential) and _ends_in_relu(block)
    }
    for layer in module.modules():
        if isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            if id(layer) in activated:
                nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
            else:
                nn.init.xavier_uniform_(layer.weight)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)


def _ends_in_relu(block: nn.Sequential) -> bool:
    """A ``(layer, ReLU)`` pair as `conv_relu`, `upconv_relu` and PoseNet's FC build them."""
    return len(block) == 2 and isinstance(block[1], nn.ReLU)


class ScaledSigmoid(nn.Module):
    """``max_value · sigmoid(x)``: an output in ``(0, max_value)``, e.g. disparity as a width fraction."""

    def __init__(self, max_value: float) -> None:
        super().__init__()
        if max_value <= 0:
            raise ValueError(f"max_value must be positive, got {max_value}")
        self.max_value = float(max_value)

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: any -> same."""
        return self.max_value * torch.sigmoid(x)

    def extra_repr(self) -> str:
        return f"max_value={self.max_value}"


class EncoderDecoder(nn.Module):
    """The paper's DispNet encoder-decoder (appendix table) with a configurable prediction head.

    Encoder ``conv1…conv5b`` (7x7, 5x5, then 3x3; each stage a stride-2 conv then a stride-1 conv;
    32, 64, 128, 256, 512 channels) takes the input to 1/32 resolution. The decoder doubles the resolution
    with ``upconvN``, concatenates the encoder skip of the same scale, and fuses with ``iconvN``. From 1/8
    down to full resolution a 3x3 head ``predN`` (the table's dispN) emits ``out_channels`` maps, and the
    prediction upsampled x2 (``*`` in the table) is concatenated into the next ``iconv`` input:

    ====== ============================= ==========================
    layer  input                         channels in -> out
    ====== ============================= ==========================
    iconv5 upconv5 + conv4b              256+256 -> 256
    iconv4 upconv4 + conv3b              128+128 -> 128
    iconv3 upconv3 + conv2b + pred4*     64+64+C -> 64
    iconv2 upconv2 + conv1b + pred3*     32+32+C -> 32
    iconv1 upconv1 + pred2*              16+C -> 16
    ====== ============================= ==========================

    with ``C = out_channels``. ReLU follows every layer except the heads, which use ``output_activation``.

    Args:
        in_channels: channels of the input image tensor.
        out_channels: channels of every prediction.
        output_activation: applied to each head's output (e.g. :class:`ScaledSigmoid` or ``nn.Identity``).
        normalize_input: feed the input through `normalize_image` first (an image input in [0, 1]).

    ``forward(x: B,in_channels,H,W)`` with ``H, W`` multiples of 32 returns
    ``(pred1: B,C,H,W, pred2: B,C,H/2,W/2, pred3: B,C,H/4,W/4, pred4: B,C,H/8,W/8)``, finest first.
    """

    def __init__(
        self, in_channels: int, out_channels: int, output_activation: nn.Module, normalize_input: bool = False
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.normalize_input = normalize_input
        self.out_channels = out_channels
        # Attributes rather than globals, so that torch.jit.script can read them in forward.
        self.net_name = type(self).__name__
        self.size_multiple = SIZE_MULTIPLE
        c = out_channels
        self.conv1 = conv_relu(in_channels, 32, 7, 2)
        self.conv1b = conv_relu(32, 32, 7, 1)
        self.conv2 = conv_relu(32, 64, 5, 2)
        self.conv2b = conv_relu(64, 64, 5, 1)
        self.conv3 = conv_relu(64, 128, 3, 2)
        self.conv3b = conv_relu(128, 128, 3, 1)
        self.conv4 = conv_relu(128, 256, 3, 2)
        self.conv4b = conv_relu(256, 256, 3, 1)
        self.conv5 = conv_relu(256, 512, 3, 2)
        self.conv5b = conv_relu(512, 512, 3, 1)

        self.upconv5 = upconv_relu(512, 256)
        self.iconv5 = conv_relu(256 + 256, 256, 3, 1)
        self.upconv4 = upconv_relu(256, 128)
        self.iconv4 = conv_relu(128 + 128, 128, 3, 1)
        self.pred4 = nn.Conv2d(128, c, 3, padding=1)
        self.upconv3 = upconv_relu(128, 64)
        self.iconv3 = conv_relu(64 + 64 + c, 64, 3, 1)
        self.pred3 = nn.Conv2d(64, c, 3, padding=1)
        self.upconv2 = upconv_relu(64, 32)
        self.iconv2 = conv_relu(32 + 32 + c, 32, 3, 1)
        self.pred2 = nn.Conv2d(32, c, 3, padding=1)
        self.upconv1 = upconv_relu(32, 16)
        self.iconv1 = conv_relu(16 + c, 16, 3, 1)
        self.pred1 = nn.Conv2d(16, c, 3, padding=1)
        self.output_activation = output_activation
        init_weights(self)

    def heads(self) -> tuple[nn.Conv2d, nn.Conv2d, nn.Conv2d, nn.Conv2d]:
        """The four prediction convolutions, finest first (pred1 … pred4)."""
        return self.pred1, self.pred2, self.pred3, self.pred4

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``B,in_channels,H,W`` -> 4 predictions ``B,out_channels,H/2^s,W/2^s``, s = 0…3."""
        check_image_input(x, self.in_channels, self.size_multiple, self.net_name)
        if self.normalize_input:
            x = normalize_image(x)
        skip1 = self.conv1b(self.conv1(x))  # B,32,H/2,W/2
        skip2 = self.conv2b(self.conv2(skip1))  # B,64,H/4,W/4
        skip3 = self.conv3b(self.conv3(skip2))  # B,128,H/8,W/8
        skip4 = self.conv4b(self.conv4(skip3))  # B,256,H/16,W/16
        bottleneck = self.conv5b(self.conv5(skip4))  # B,512,H/32,W/32

        feat5 = self.iconv5(torch.cat((self.upconv5(bottleneck), skip4), dim=1))  # B,256,H/16
        feat4 = self.iconv4(torch.cat((self.upconv4(feat5), skip3), dim=1))  # B,128,H/8
        pred4 = self.output_activation(self.pred4(feat4))
        feat3 = self.iconv3(torch.cat((self.upconv3(feat4), skip2, upsample2x(pred4)), dim=1))  # H/4
        pred3 = self.output_activation(self.pred3(feat3))
        feat2 = self.iconv2(torch.cat((self.upconv2(feat3), skip1, upsample2x(pred3)), dim=1))  # H/2
        pred2 = self.output_activation(self.pred2(feat2))
        feat1 = self.iconv1(torch.cat((self.upconv1(feat2), upsample2x(pred2)), dim=1))  # H
        pred1 = self.output_activation(self.pred1(feat1))
        return pred1, pred2, pred3, pred4

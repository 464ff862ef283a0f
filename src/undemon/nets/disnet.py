"""DISNet: the deep image sampler that predicts the opposite stereo view from an image and a disparity."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from undemon.geometry import image_pyramid, warp_horizontal
from undemon.nets.layers import IMAGE_MEAN, EncoderDecoder, normalize_image

#: What DISNet's heads add their output to: nothing, the source image, or its bilinear warp.
RESIDUALS: tuple[str, ...] = ("none", "source", "warp")


class DISNet(EncoderDecoder):
    """Deep Image Sampler: DispNet's encoder-decoder with a 4-channel input and 3-channel linear heads.

    The paper: DISNet "is also similar to the DispNet except the output layers", which "have 3-channels
    for R, G, B" and "no activation functions"; it takes "a left or a right image and the corresponding
    disparity". So the layers are those of :class:`DispNet`, except conv1 takes 4 channels and the
    upsampled coarser prediction concatenated into iconv3 / iconv2 / iconv1 now has 3 channels (inputs
    64+64+3, 32+32+3, 16+3). 8,007,756 parameters; weights as DispNet's (He before ReLUs, Xavier in the
    heads).

    What the paper leaves open, and what :meth:`sample` fixes (docs/paper_recipe.md, results.md §11): the
    two reconstructions need opposite shifts (the left view reads the right image at ``x - d_l``, the
    right view the left image at ``x + d_r``), so a shared net fed an unsigned disparity cannot tell which
    way to move pixels. With ``mirror`` every call is the same task: the left view is rebuilt from the
    mirrored right image and mirrored ``d_l`` (which turns ``x - d`` into ``x + d``) and mirrored back;
    without it the disparity channel carries the signed shift. The disparity enters scaled by
    ``disp_gain`` (``1/max_disp`` in the model, so that it spans ~[0, 1] like the image), the image
    channels centred as DispNet's. ``residual`` says what the heads' output is added to at each scale:
    ``warp`` (the model's default), the bilinear sampler's warp of the source by that disparity, so the
    net learns what the geometric warp misses (the paper: DISNet's "higher order regression" beside the
    sampler's "geometry constraints") and follows its disparity by construction; ``source``, the source
    image; ``none``, nothing, the paper's literal heads (their biases then start at the mean image value).
    ``forward(x: B,4,H,W)`` is the bare net on an encoded input (channels 0-2 the centred source,
    channel 3 the scaled disparity; ``H, W`` multiples of 32) and returns its four heads
    ``(B,3,H,W, B,3,H/2,W/2, B,3,H/4,W/4, B,3,H/8,W/8)``, finest first, unbounded.

    Args:
        disp_gain: factor of the disparity channel (disparity as a fraction of the width).
        mirror: rebuild left views through the mirrored images (above); ``False``: signed disparity.
        residual: one of :data:`RESIDUALS` (above).
    """

    def __init__(self, disp_gain: float = 1.0, mirror: bool = True, residual: str = "warp") -> None:
        super().__init__(in_channels=4, out_channels=3, output_activation=nn.Identity())
        if disp_gain <= 0:
            raise ValueError(f"disp_gain must be positive, got {disp_gain}")
        if residual not in RESIDUALS:
            raise ValueError(f"residual must be one of {RESIDUALS}, got {residual!r}")
        self.disp_gain, self.mirror, self.residual = float(disp_gain), bool(mirror), residual
        if self.residual == "none":
            with torch.no_grad():
                for head in self.heads():
                    assert head.bias is not None  # built with biases; narrows the type for mypy
                    nn.init.constant_(head.bias, IMAGE_MEAN)

    def sample(self, source: Tensor, disp: Tensor, to_left: Tensor) -> list[Tensor]:
        """DISNet's estimate of the other view of each stereo ``source``, at 4 scales, finest first.

        Args:
            source: ``N,3,H,W`` images in [0, 1].
            disp: ``N,1,H,W`` positive disparity of the view to rebuild, a fraction of the width (``d_l``
                when rebuilding a left view from a right image, ``d_r`` for the right view).
            to_left: ``N`` bool: row ``i`` rebuilds a left view from a right image (the bilinear
                sampler's ``warp(source, -disp)``); False: a right view from a left image (``+disp``).

        Returns:
            4 tensors ``N,3,H/2^s,W/2^s`` in the views' own orientation.
        """
        flip = to_left.view(-1, 1, 1, 1)
        if self.mirror:
            source = torch.where(flip, source.flip(-1), source)
            shift = torch.where(flip, disp.flip(-1), disp)
        else:
            shift = torch.where(flip, -disp, disp)
        outputs = list(self(torch.cat((normalize_image(source), shift * self.disp_gain), dim=1)))
        if self.residual != "none":
            sources = image_pyramid(source, len(outputs))
            if self.residual == "warp":
                shifts = image_pyramid(shift, len(outputs))
                sources = [warp_horizontal(s, d) for s, d in zip(sources, shifts, strict=True)]
            outputs = [o + s for o, s in zip(outputs, sources, strict=True)]
        if self.mirror:
            outputs = [torch.where(flip, o.flip(-1), o) for o in outputs]
        return outputs

    def extra_repr(self) -> str:
        return f"disp_gain={self.disp_gain}, mirror={self.mirror}, residual={self.residual}"


def stereo_sample(disnet: DISNet, left: Tensor, right: Tensor, d_l: Tensor, d_r: Tensor) -> list[Tensor]:
    """DISNet's reconstructions of both views in one pass, ``[I''_l; I''_r]`` ``2B,3,h,w`` per scale:
    ``I''_l`` from ``(I_r, d_l)``, ``I''_r`` from ``(I_l, d_r)`` (images ``B,3,H,W``, disparities
    ``B,1,H,W``), rows ordered as the stereo terms stack the views."""
    b = left.shape[0]
    to_left = torch.arange(2 * b, device=left.device) < b
    return disnet.sample(torch.cat((right, left)), torch.cat((d_l, d_r)), to_left)

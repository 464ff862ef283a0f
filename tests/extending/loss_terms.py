"""A loss term of one's own (docs/extending.md, "Add a loss term"): monodepth2's per-pixel minimum
reprojection, over the two temporal sources of a snippet, reusing the photometric maps of undemon."""

from __future__ import annotations

import torch
from torch import Tensor

from undemon.losses import LossMap
from undemon.terms import LossInputs, LossTerm


class MinimumReprojection(LossTerm):
    """``mean_p min_i e_i(p)``: at each pixel the photometric error of the best-matching source ``i``.

    ``e_i = SSIM map + L1 map`` of ``I_t`` against its reconstruction from source ``i``; a pixel counts
    where every source's SSIM window is valid (its weight)."""

    needs = ("posenet",)

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        warped, _ = inputs.temporal(scale)
        target = inputs.targets[scale][: inputs.batch_size]
        errors, weight = [], None
        for i in range(warped.shape[1]):
            ssim, l1 = inputs.photometric.appearance(target, warped[:, i])
            errors.append(ssim.value + l1.value)
            weight = ssim.weight
        return (LossMap(torch.stack(errors).amin(dim=0), weight),)

    def reduce(self, maps: tuple[LossMap, ...], scale: int) -> Tensor:
        return maps[0].mean()

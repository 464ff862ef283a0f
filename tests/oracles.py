"""Stand-ins for trained networks that return known answers, for feeding ground truth back through the
evaluation (``undemon.eval.runner.evaluate``)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

#: The backend an oracle runs behind: stateful, so it cannot be traced; ``eager`` calls it once per batch.
ORACLE = "eager"


class DisparityOracle(nn.Module):
    """A "DispNet" that returns given disparities ``[N, H, W]`` (fraction of the width) in call order (the
    loader keeps split order), as the finest scale with left = right channel."""

    def __init__(self, disparities: Tensor) -> None:
        super().__init__()
        self.disparities = disparities
        self.served = 0

    def forward(self, x: Tensor) -> tuple[Tensor]:
        batch = self.disparities[self.served : self.served + x.shape[0]]
        self.served += x.shape[0]
        return (torch.stack([batch, batch], dim=1),)

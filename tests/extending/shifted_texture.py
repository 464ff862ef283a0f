"""A dataset defined outside ``src/`` (docs/extending.md, "Add a dataset"): random textures seen by a
rectified rig with every pixel at one disparity, so the ground-truth depth is known exactly.

Layout of ``root``: ``rig.yaml`` (``focal`` in px, ``baseline`` in m; read by this dataset's own
calibration reader) and split lists of texture seeds, one per line (``train.txt``, ``val.txt``,
``test.txt``). The images are generated at the network size, which is therefore their native size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml
from torch import Tensor

from undemon.data.base import StereoDataset
from undemon.errors import DataError


def read_rig(root: Path) -> tuple[float, float]:
    """``(focal px, baseline m)`` of ``root/rig.yaml``."""
    path = root / "rig.yaml"
    if not path.is_file():
        raise DataError(path, "calibration not found (focal: <px>, baseline: <m>)")
    rig = yaml.safe_load(path.read_text())
    return float(rig["focal"]), float(rig["baseline"])


class ShiftedTextureDataset(StereoDataset):
    """``right`` is ``left`` moved ``disparity_px`` pixels to the left: depth ``focal·baseline/disparity``
    everywhere (stereo pairs only, ``num_frames = 1``)."""

    ground_truth_kinds = frozenset({"depth"})
    root_layout = "a folder with rig.yaml and split lists of seeds (train.txt, val.txt, test.txt)"
    ground_truth_source = "constant disparity"

    # The DataModule passes every argument of the contract; ``disparity_px`` is this dataset's option.
    def __init__(
        self, root: Path, split_file: Path, height: int, width: int, num_frames: int, with_gt: bool,
        disparity_px: int = 4,
    ) -> None:  # fmt: skip
        if num_frames != 1:
            raise ValueError(f"stereo pairs only: num_frames must be 1, got {num_frames}")
        self.root = root
        self.focal, self.baseline = read_rig(root)
        self.seeds = [int(line) for line in split_file.read_text().split()]
        self.size = (height, width)
        self.with_gt = with_gt
        self.disparity_px = disparity_px

    def __len__(self) -> int:
        return len(self.seeds)

    def camera(self, index: int) -> tuple[np.ndarray, tuple[int, int], float]:
        h, w = self.size
        K = np.array([[self.focal, 0.0, (w - 1) / 2], [0.0, self.focal, (h - 1) / 2], [0.0, 0.0, 1.0]])
        return K, self.size, self.baseline

    def gt_depth(self, index: int) -> Tensor:
        return torch.full(self.size, self.focal * self.baseline / self.disparity_px)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        h, w = self.size
        generator = torch.Generator().manual_seed(self.seeds[index])
        texture = torch.rand(3, h, w + self.disparity_px, generator=generator)
        K, native, baseline = self.camera(index)
        sample = {
            "left": texture[:, :, :w],
            "right": texture[:, :, self.disparity_px :],  # left pixel x is right pixel x - d
            "K": torch.from_numpy(K).float(),
            "baseline": torch.tensor(baseline, dtype=torch.float32),
            "index": torch.tensor(index),
            "native_size": torch.tensor(native),
            "native_focal": torch.tensor(self.focal, dtype=torch.float32),
        }
        if self.with_gt:
            sample["gt_depth"] = self.gt_depth(index)
            sample["gt_focal"] = torch.tensor(self.focal, dtype=torch.float32)
        return sample

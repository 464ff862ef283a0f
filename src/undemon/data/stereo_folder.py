"""Your own rectified stereo rig: a folder of left/right pairs with a two-number calibration.

Layout::

    <root>/
      left/<name>.png|.jpg       rectified left images (any names; sorted by name = time order)
      right/<name>.png|.jpg      the right image of each pair, with exactly the same file name
      calib.yaml  or  calib.txt  at the native image size:
                                   focal: 718.9      (px, required; fx = fy)
                                   baseline: 0.54    (m, required; right camera at +baseline along x)
                                   cx: 607.2         (px, optional, default (W - 1) / 2)
                                   cy: 185.2         (px, optional, default (H - 1) / 2)
      train_files.txt ...        optional split lists: one left file name per line

``calib.txt`` uses the KITTI ``key: value`` syntax, ``calib.yaml`` YAML; exactly one of them must exist.
All images must have one native size (the calibration's). For ``num_frames > 1`` the folder is one
sequence in sorted-name order (zero-pad frame numbers); temporal sources of a frame are its neighbours in
that order (``t+1`` for 2 frames, ``t-1, t+1`` for 3). Without a split list the samples are the frames
that have every neighbour (the first/last ``num_frames // 2`` frames serve only as sources); a split list
naming a frame without neighbours is an error.

Samples have the keys of :class:`undemon.data.datasets.KittiDataset` (no ground truth).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml
from torch import Tensor
from torch.utils.data import Dataset

from undemon.data.datasets import scale_intrinsics
from undemon.errors import DataError
from undemon.kitti.calib import read_calib_file
from undemon.kitti.files import image_to_tensor, read_image, read_image_size
from undemon.kitti.frames import source_offsets

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_CALIB_KEYS = {"focal": True, "baseline": True, "cx": False, "cy": False}  # key -> required


def read_folder_calib(root: str | Path) -> dict[str, float]:
    """``{focal, baseline[, cx, cy]}`` from ``<root>/calib.yaml`` or ``<root>/calib.txt``.

    Raises:
        DataError: neither or both files, unparsable content, a missing required key, an unknown key,
            a non-numeric value, or a non-positive focal/baseline.
    """
    root = Path(root)
    yaml_path, txt_path = root / "calib.yaml", root / "calib.txt"
    if yaml_path.is_file() and txt_path.is_file():
        raise DataError(root, "both calib.yaml and calib.txt exist; keep exactly one")
    if yaml_path.is_file():
        path = yaml_path
        try:
            values = yaml.safe_load(yaml_path.read_text())
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            line = mark.line + 1 if mark is not None else None
            raise DataError(path, f"invalid YAML ({getattr(err, 'problem', err)})", line=line) from None
        if not isinstance(values, dict):
            raise DataError(path, "expected a mapping 'focal: <px>', 'baseline: <m>' [, 'cx', 'cy']")
    elif txt_path.is_file():
        path = txt_path
        values = {}
        for key, value in read_calib_file(txt_path).items():
            values[key] = value[0] if not isinstance(value, str) and value.size == 1 else value
    else:
        raise DataError(
            root / "calib.yaml", "calibration not found (nor calib.txt); needs focal and baseline"
        )
    calib: dict[str, float] = {}
    for key, value in values.items():
        if key not in _CALIB_KEYS:
            raise DataError(path, f"unknown key {key!r} (expected {sorted(_CALIB_KEYS)})")
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise DataError(path, f"key {key!r}: expected one number, got {value!r}")
        calib[key] = float(value)
    for key, required in _CALIB_KEYS.items():
        if required and key not in calib:
            raise DataError(path, f"missing required key {key!r} (focal in px at native size, baseline in m)")
    for key in ("focal", "baseline"):
        if calib[key] <= 0:
            raise DataError(path, f"key {key!r} must be positive, got {calib[key]}")
    return calib


class StereoFolderDataset(Dataset):
    """Stereo pairs (and temporal snippets) from the folder layout in the module docstring.

    Args:
        root: the folder.
        height, width: network resolution.
        num_frames: 1, 2 or an odd number (temporal snippet length).
        split_file: optional list of left file names (one per line); ``None`` = every usable frame.
    """

    def __init__(
        self,
        root: str | Path,
        height: int,
        width: int,
        num_frames: int = 1,
        split_file: str | Path | None = None,
    ) -> None:
        self.root = Path(root)
        self.size = (int(height), int(width))
        self.offsets = source_offsets(num_frames)
        self.num_frames = num_frames
        self.calib = read_folder_calib(self.root)
        self.frames = self._list_frames()
        position = {name: i for i, name in enumerate(self.frames)}
        margin_lo = -min(self.offsets, default=0)
        margin_hi = max(self.offsets, default=0)
        if split_file is None:
            self.split_file: Path | None = None
            self.targets = list(range(margin_lo, len(self.frames) - margin_hi))
            if not self.targets:
                raise DataError(
                    self.root / "left", f"{len(self.frames)} frames: too few for num_frames={num_frames}"
                )
        else:
            self.split_file = Path(split_file)
            self.targets = self._parse_split(self.split_file, position, margin_lo, margin_hi)

    def _list_frames(self) -> list[str]:
        left_dir, right_dir = self.root / "left", self.root / "right"
        if not left_dir.is_dir():
            raise DataError(left_dir, "folder of left images not found")
        names = []
        for path in sorted(left_dir.iterdir()):
            if path.name.startswith("."):
                continue  # hidden files (.DS_Store, editor swap files) are not data
            if path.suffix.lower() not in IMAGE_SUFFIXES:
                raise DataError(path, f"not an image: left/ may only hold {'/'.join(IMAGE_SUFFIXES)} files")
            if not (right_dir / path.name).is_file():
                raise DataError(
                    right_dir / path.name, f"right image of {path} not found (same name expected)"
                )
            names.append(path.name)
        if not names:
            raise DataError(left_dir, f"no images ({'/'.join(IMAGE_SUFFIXES)}) found")
        return names

    def _parse_split(self, path: Path, position: dict[str, int], margin_lo: int, margin_hi: int) -> list[int]:
        try:
            lines = path.read_text().splitlines()
        except OSError as err:
            raise DataError(path, f"cannot read split file ({err})") from None
        while lines and not lines[-1].strip():
            lines.pop()
        if not lines:
            raise DataError(path, "split file is empty")
        targets = []
        for lineno, line in enumerate(lines, start=1):
            name = line.strip()
            if name not in position:
                raise DataError(
                    path,
                    f"expected the file name of an image in {self.root / 'left'}, got {name!r}",
                    line=lineno,
                )
            i = position[name]
            if not margin_lo <= i < len(self.frames) - margin_hi:
                raise DataError(
                    path,
                    f"{name} lacks the temporal neighbours num_frames={self.num_frames} needs"
                    f" (offsets {list(self.offsets)} in sorted order)",
                    line=lineno,
                )
            targets.append(i)
        return targets

    def __len__(self) -> int:
        return len(self.targets)

    def intrinsics(self, native_size: tuple[int, int]) -> np.ndarray:
        """``(3,3)`` intrinsics at network resolution for images of native ``(H, W)``."""
        h, w = native_size
        f = self.calib["focal"]
        K = np.array(
            [
                [f, 0.0, self.calib.get("cx", (w - 1) / 2)],
                [0.0, f, self.calib.get("cy", (h - 1) / 2)],
                [0, 0, 1],
            ]
        )
        return scale_intrinsics(K, native_size, self.size)

    def _view(self, side: str, frame: int, native: tuple[int, int] | None) -> tuple[Tensor, tuple[int, int]]:
        path = self.root / side / self.frames[frame]
        img = read_image(path)
        size = (img.height, img.width)
        if native is not None and size != native:
            raise DataError(
                path,
                f"image is {size[0]}x{size[1]} (HxW), expected {native[0]}x{native[1]}"
                " like the other images of the sample (one calibration = one size)",
            )
        return image_to_tensor(img, self.size), size

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        t = self.targets[index]
        left, native = self._view("left", t, None)
        sample = {"left": left, "right": self._view("right", t, native)[0]}
        if self.offsets:
            sample["sources"] = torch.stack([self._view("left", t + o, native)[0] for o in self.offsets])
            sample["sources_right"] = torch.stack(
                [self._view("right", t + o, native)[0] for o in self.offsets]
            )
        sample["K"] = torch.from_numpy(self.intrinsics(native)).float()
        sample["baseline"] = torch.tensor(self.calib["baseline"], dtype=torch.float32)
        sample["index"] = torch.tensor(index, dtype=torch.int64)
        sample["native_size"] = torch.tensor(native, dtype=torch.int64)
        sample["native_focal"] = torch.tensor(self.calib["focal"], dtype=torch.float32)
        return sample

    def camera(self, index: int) -> tuple[np.ndarray, tuple[int, int], float]:
        """``(K at network resolution (3,3), native (H, W), baseline)`` of sample ``index``."""
        native = read_image_size(self.root / "left" / self.frames[self.targets[index]])
        return self.intrinsics(native), native, self.calib["baseline"]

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
      disp/<stem>.png|.pfm|.npy  optional ground-truth left disparity in pixels at the native size,
                                 named like the left image (its extension replaced): 8- or 16-bit PNG
                                 (value = px), PFM or .npy float (0 or inf = unknown)
      train_files.txt ...        optional split lists: one left file name per line

``calib.txt`` uses the KITTI ``key: value`` syntax, ``calib.yaml`` YAML; exactly one of them must exist.
All images must have one native size (the calibration's). For ``num_frames > 1`` the folder is one
sequence in sorted-name order (zero-pad frame numbers); temporal sources of a frame are its neighbours in
that order (``t+1`` for 2 frames, ``t-1, t+1`` for 3). Without a split list the samples are the frames
that have every neighbour (the first/last ``num_frames // 2`` frames serve only as sources); a split list
naming a frame without neighbours is an error.

Samples have the keys of the data contract (:mod:`undemon.data.base`); with ``with_gt`` also ``gt_disp``
(``H,W`` float32 px at the native size, 0 = unknown), as the KITTI 2015 dataset has it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch
import yaml
from torch import Tensor

from undemon.data.base import StereoDataset, resize_intrinsics_pixel_centres
from undemon.errors import DataError
from undemon.io import atomic_open
from undemon.kitti.calib import read_calib_file
from undemon.kitti.files import image_to_tensor, open_image, read_image, read_image_size
from undemon.kitti.frames import source_offsets

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: Ground-truth disparity files of ``disp/``, by extension.
DISPARITY_SUFFIXES = (".png", ".pfm", ".npy")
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


# ------------------------------------------------------------------------------ ground-truth disparity
def write_pfm(path: str | Path, disparity: np.ndarray, durable: bool = True) -> None:
    """A single-channel little-endian PFM (``Pf``, rows bottom to top) of ``(H, W)`` float values."""
    values = np.asarray(disparity, dtype="<f4")
    if values.ndim != 2:
        raise ValueError(f"expected an (H, W) array, got shape {values.shape}")
    header = f"Pf\n{values.shape[1]} {values.shape[0]}\n-1.0\n".encode("ascii")
    with atomic_open(path, durable=durable) as handle:
        handle.write(header + np.ascontiguousarray(values[::-1]).tobytes())


def read_pfm(path: str | Path) -> np.ndarray:
    """``(H, W)`` float32 of a single-channel PFM (Middlebury's format: ``Pf``, bottom-to-top rows).

    Raises:
        DataError: not a single-channel PFM, a malformed header or a truncated file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DataError(path, f"cannot read ({err})") from None
    # Three whitespace-separated header fields after the magic, then exactly one whitespace byte.
    match = re.match(rb"(P[fF])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s", data)
    if match is None:
        raise DataError(path, "not a PFM file (expected 'Pf', width, height, scale)")
    if match.group(1) != b"Pf":
        raise DataError(path, "colour PFM ('PF'): a disparity needs one channel ('Pf')")
    width, height, scale = int(match.group(2)), int(match.group(3)), float(match.group(4))
    body = data[match.end() :]
    if len(body) < 4 * width * height:
        raise DataError(path, f"truncated: {len(body)} bytes of pixels for {width}x{height} floats")
    values = np.frombuffer(body[: 4 * width * height], dtype="<f4" if scale < 0 else ">f4")
    return values.reshape(height, width)[::-1].astype(np.float32)


def read_disparity(path: str | Path) -> np.ndarray:
    """``(H, W)`` float32 ground-truth disparity in pixels from a ``disp/`` file, unknown pixels as 0.

    PNG: 8- or 16-bit single channel, value = pixels, 0 = unknown. PFM / ``.npy``: float, 0 or +inf =
    unknown.

    Raises:
        DataError: an unreadable file, an unsupported extension or PNG mode, a NaN or a negative value.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        img = open_image(path)
        if img.mode not in ("L", "I;16", "I;16B", "I;16L", "I"):
            raise DataError(
                path, f"expected a single-channel 8- or 16-bit PNG (px), got PIL mode {img.mode!r}"
            )
        values = np.asarray(img, dtype=np.float32)
    elif suffix == ".pfm":
        values = read_pfm(path)
    elif suffix == ".npy":
        try:
            values = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise DataError(path, f"not a readable .npy array ({err})") from None
        if values.ndim != 2 or not np.issubdtype(values.dtype, np.number):
            raise DataError(path, f"expected an (H, W) numeric array, got {values.dtype} {values.shape}")
        values = values.astype(np.float32)
    else:
        raise DataError(path, f"unsupported disparity file (expected {'/'.join(DISPARITY_SUFFIXES)})")
    if np.isnan(values).any():
        raise DataError(path, "disparity contains NaN (unknown pixels must be 0 or inf)")
    if (values < 0).any():
        raise DataError(path, f"negative disparity {float(values.min())} (pixels, 0 or inf = unknown)")
    return np.where(np.isinf(values), 0.0, values).astype(np.float32)


class StereoFolderDataset(StereoDataset):
    """Stereo pairs (and temporal snippets) from the folder layout in the module docstring.

    Args:
        root: the folder.
        height, width: network resolution.
        num_frames: 1, 2 or an odd number (temporal snippet length).
        split_file: optional list of left file names (one per line); ``None`` = every usable frame (with
            ``with_gt``: every frame that has a ``disp/`` file, the others counted in
            :attr:`num_without_gt`).
        with_gt: add ``gt_disp`` to the samples; every sample needs its ``disp/`` file.
    """

    ground_truth_kinds = frozenset({"disparity"})
    root_layout = "a folder with left/, right/ and calib.yaml (undemon.data.stereo_folder)"
    needs_split = False
    ground_truth_source = "disp/"

    def __init__(
        self,
        root: str | Path,
        height: int,
        width: int,
        num_frames: int = 1,
        split_file: str | Path | None = None,
        with_gt: bool = False,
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
        self.with_gt = with_gt
        #: Frames left out because they have no ground truth (``with_gt`` without a split list).
        self.num_without_gt = 0
        if split_file is None:
            self.split_file: Path | None = None
            self.targets = list(range(margin_lo, len(self.frames) - margin_hi))
            if not self.targets:
                raise DataError(
                    self.root / "left", f"{len(self.frames)} frames: too few for num_frames={num_frames}"
                )
            if with_gt:
                with_disp = [t for t in self.targets if self.disparity_path(t) is not None]
                if not with_disp:
                    raise DataError(
                        self.root / "disp",
                        f"no ground-truth disparity for any of the {len(self.targets)} left images"
                        f" ({'/'.join(DISPARITY_SUFFIXES)} files named like them)",
                    )
                self.num_without_gt = len(self.targets) - len(with_disp)
                self.targets = with_disp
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

    @property
    def names(self) -> list[str]:
        """The left file name of every sample, in sample order."""
        return [self.frames[t] for t in self.targets]

    def disparity_path(self, frame: int) -> Path | None:
        """The ``disp/`` file of frame ``frame`` (left file name, extension replaced), or ``None``.

        Raises:
            DataError: two candidates (e.g. ``x.png`` and ``x.pfm``).
        """
        stem = Path(self.frames[frame]).stem
        found = [p for p in (self.root / "disp" / (stem + ext) for ext in DISPARITY_SUFFIXES) if p.is_file()]
        if len(found) > 1:
            raise DataError(found[1], f"two ground-truth files for {self.frames[frame]}: keep one of {found}")
        return found[0] if found else None

    def check_files(self) -> None:
        """With ``with_gt``: every sample has its ``disp/`` file (images were listed at construction).

        Raises:
            DataError: naming the first missing ground-truth file.
        """
        if not self.with_gt:
            return
        for t in self.targets:
            if self.disparity_path(t) is None:
                stem = Path(self.frames[t]).stem
                raise DataError(
                    self.root / "disp" / f"{stem}.png",
                    f"ground-truth disparity of {self.frames[t]} not found"
                    f" ({'/'.join(DISPARITY_SUFFIXES)} named like the left image)",
                )

    def _gt_disp(self, frame: int, native: tuple[int, int]) -> Tensor:
        path = self.disparity_path(frame)
        if path is None:
            self.check_files()  # raises, naming the missing file
            raise AssertionError("unreachable")
        disp = read_disparity(path)
        if disp.shape != native:
            raise DataError(
                path,
                f"disparity is {disp.shape[0]}x{disp.shape[1]} (HxW), expected {native[0]}x{native[1]}"
                " like its left image",
            )
        return torch.from_numpy(disp)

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
        return resize_intrinsics_pixel_centres(K, native_size, self.size)

    def _view(
        self, side: str, frame: int, native: tuple[int, int] | None, scale: float | None = None
    ) -> tuple[Tensor, tuple[int, int]]:
        """One view at the network size (or at ``scale`` of its native size) and its native size."""
        path = self.root / side / self.frames[frame]
        img = read_image(path)
        size = (img.height, img.width)
        if native is not None and size != native:
            raise DataError(
                path,
                f"image is {size[0]}x{size[1]} (HxW), expected {native[0]}x{native[1]}"
                " like the other images of the sample (one calibration = one size)",
            )
        out = self.size if scale is None else (max(1, round(size[0] * scale)), max(1, round(size[1] * scale)))
        return image_to_tensor(img, out), size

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
        if self.with_gt:
            sample["gt_disp"] = self._gt_disp(t, native)
        return sample

    def pair(self, index: int, scale: float = 1.0) -> tuple[Tensor, Tensor]:
        """The left and right views ``3,h,w`` of sample ``index`` at ``scale`` of their native size (not
        the network's), e.g. for matching the pair itself."""
        t = self.targets[index]
        left, native = self._view("left", t, None, scale)
        return left, self._view("right", t, native, scale)[0]

    def camera(self, index: int) -> tuple[np.ndarray, tuple[int, int], float]:
        """``(K at network resolution (3,3), native (H, W), baseline)`` of sample ``index``."""
        native = read_image_size(self.root / "left" / self.frames[self.targets[index]])
        return self.intrinsics(native), native, self.calib["baseline"]

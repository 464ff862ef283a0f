"""Image helpers for the TensorBoard callbacks and ``predict.py``: colour maps, error maps, grids, PNGs.

Everything works on torch tensors in the project's image convention (float RGB in [0, 1], channels
first) and needs neither matplotlib nor torchvision. Colour maps are built from a short table of anchor
colours that are linearly interpolated; this keeps the look of matplotlib's perceptually uniform maps
(dark = small, bright = large) without the dependency.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from undemon.io import atomic_open

# Anchor colours sampled at evenly spaced positions of matplotlib's `magma` and Google's `turbo` maps
# (rounded to two decimals by eye, so close to but not identical with the originals).
_ANCHORS: Final[dict[str, tuple[tuple[float, float, float], ...]]] = {
    "magma": (
        (0.00, 0.00, 0.02),
        (0.09, 0.06, 0.23),
        (0.25, 0.07, 0.44),
        (0.42, 0.11, 0.51),
        (0.58, 0.17, 0.51),
        (0.75, 0.23, 0.46),
        (0.90, 0.33, 0.39),
        (0.98, 0.52, 0.38),
        (0.99, 0.75, 0.53),
        (0.99, 0.99, 0.75),
    ),
    "turbo": (
        (0.19, 0.07, 0.23),
        (0.27, 0.40, 0.89),
        (0.16, 0.69, 0.94),
        (0.14, 0.91, 0.70),
        (0.48, 1.00, 0.33),
        (0.82, 0.91, 0.21),
        (0.99, 0.68, 0.18),
        (0.94, 0.37, 0.07),
        (0.76, 0.15, 0.01),
        (0.48, 0.02, 0.01),
    ),
}

CMAPS: Final[tuple[str, ...]] = tuple(_ANCHORS)
"""Names accepted by :func:`colorize`."""

_Bound = float | Tensor | None


def per_sample_percentile(x: Tensor, percentile: float) -> Tensor:
    """The ``percentile``-th percentile (nearest rank) of each sample of ``x: B,...``; returns ``B``.

    Uses ``kthvalue`` rather than ``torch.quantile``, which refuses inputs above 2^24 elements (a batch
    of full-resolution images).
    """
    flat = x.detach().reshape(x.shape[0], -1)
    k = round(percentile / 100.0 * (flat.shape[1] - 1)) + 1
    return flat.kthvalue(k, dim=1).values


def _per_sample_bound(bound: _Bound, flat: Tensor, default_percentile: float) -> Tensor:
    """Resolve a colour-range bound to one value per sample, shape ``B,1``.

    ``flat`` is ``B,N``. A ``None`` bound is the ``default_percentile`` of each sample, so every image of
    a batch uses its own range (as monodepth2 does for its disparity images).
    """
    if bound is None:
        return per_sample_percentile(flat, default_percentile)[:, None]
    value = torch.as_tensor(bound, dtype=flat.dtype, device=flat.device).reshape(-1, 1)
    if value.shape[0] not in (1, flat.shape[0]):
        raise ValueError(f"a colour-range bound needs 1 or B={flat.shape[0]} values, got {value.shape[0]}")
    return value.expand(flat.shape[0], 1)


def colorize(
    x: Tensor,
    vmin: _Bound = None,
    vmax: _Bound = None,
    cmap: str = "magma",
    percentile: float = 95.0,
) -> Tensor:
    """Map a scalar image to RGB with a procedurally generated colour map.

    Args:
        x: ``B,1,H,W`` or ``H,W`` values (e.g. disparity or a per-pixel error); must be finite.
        vmin: value mapped to the first colour: a float, a ``B`` tensor (one per sample) or ``None`` for
            each sample's minimum.
        vmax: value mapped to the last colour, same forms; ``None`` means each sample's ``percentile``-th
            percentile (:func:`per_sample_percentile`). A robust maximum keeps a few extreme pixels
            (occlusion borders, near objects) from pushing the rest of the image into the dark end.
        cmap: one of :data:`CMAPS`.
        percentile: used for ``vmax=None``, in [0, 100].

    Returns:
        Float RGB in [0, 1]: ``B,3,H,W`` for a ``B,1,H,W`` input, ``3,H,W`` for an ``H,W`` input.
        Values outside ``[vmin, vmax]`` are clipped; a constant image maps to the first colour.
    """
    if cmap not in _ANCHORS:
        raise ValueError(f"unknown colour map {cmap!r}; expected one of {', '.join(CMAPS)}")
    if not 0.0 <= percentile <= 100.0:
        raise ValueError(f"percentile must be in [0, 100], got {percentile}")
    if x.ndim == 2:
        return colorize(x[None, None], vmin, vmax, cmap, percentile)[0]
    if x.ndim != 4 or x.shape[1] != 1:
        raise ValueError(f"colorize expects B,1,H,W or H,W, got shape {tuple(x.shape)}")

    b, _, h, w = x.shape
    # float32 is ample for display and makes integer inputs work too.
    flat = x.detach().reshape(b, -1).float()
    lo = _per_sample_bound(vmin, flat, 0.0)
    hi = _per_sample_bound(vmax, flat, percentile)
    t = ((flat - lo) / (hi - lo).clamp_min(1e-12)).clamp(0.0, 1.0)

    table = torch.tensor(_ANCHORS[cmap], dtype=flat.dtype, device=flat.device)  # K,3
    pos = t * (len(table) - 1)
    # Clamping the lower index to K-2 lets t == 1 interpolate to the last anchor with weight 1.
    idx = pos.floor().long().clamp(max=len(table) - 2)
    frac = (pos - idx).unsqueeze(-1)
    rgb = torch.lerp(table[idx], table[idx + 1], frac)  # B,N,3
    return rgb.permute(0, 2, 1).reshape(b, 3, h, w)


def error_map(a: Tensor, b: Tensor) -> Tensor:
    """Per-pixel photometric error ``mean_c |a - b|``.

    Args:
        a, b: ``B,C,H,W`` images of the same shape (e.g. a target view and its reconstruction).

    Returns:
        ``B,1,H,W`` mean absolute difference over the channels.
    """
    if a.shape != b.shape or a.ndim != 4:
        raise ValueError(
            f"error_map needs two B,C,H,W tensors of one shape, got {tuple(a.shape)} and {tuple(b.shape)}"
        )
    return (a - b).abs().mean(dim=1, keepdim=True)


def make_grid(
    rows: list[Tensor],
    max_images: int | None = None,
    padding: int = 2,
    pad_value: float = 1.0,
) -> Tensor:
    """Tile image batches into one picture: one row per batch, one column per sample.

    Args:
        rows: ``R`` tensors, each ``B,3,H,W`` with the same ``B, H, W`` (e.g. target, reconstruction,
            colour-mapped disparity), values in [0, 1].
        max_images: keep only the first ``max_images`` samples of every row (all when ``None``).
        padding: pixels of ``pad_value`` between and around the tiles.
        pad_value: colour of the padding (white separates dark colour maps best).

    Returns:
        ``3, R*H + (R+1)*padding, B'*W + (B'+1)*padding`` with ``B' = min(B, max_images)``.
    """
    if not rows:
        raise ValueError("make_grid needs at least one row")
    shape = rows[0].shape
    for i, row in enumerate(rows):
        if row.ndim != 4 or row.shape[1] != 3 or row.shape != shape:
            raise ValueError(
                f"make_grid row {i} has shape {tuple(row.shape)}; every row must be {tuple(shape)} (B,3,H,W)"
            )
    if max_images is not None and max_images < 1:
        raise ValueError(f"max_images must be >= 1, got {max_images}")
    b, _, h, w = shape
    n = b if max_images is None else min(b, max_images)
    p = padding
    grid = torch.full(
        (3, len(rows) * (h + p) + p, n * (w + p) + p), pad_value, dtype=rows[0].dtype, device=rows[0].device
    )
    for r, row in enumerate(rows):
        for c in range(n):
            top, left = p + r * (h + p), p + c * (w + p)
            grid[:, top : top + h, left : left + w] = row[c]
    return grid


def to_uint8(rgb: Tensor) -> np.ndarray:
    """``3,H,W`` float RGB in [0, 1] (clipped) or uint8 → ``H,W,3`` uint8 array (PIL/PNG layout)."""
    if rgb.ndim != 3 or rgb.shape[0] != 3:
        raise ValueError(f"expected a 3,H,W image, got shape {tuple(rgb.shape)}")
    rgb = rgb.detach().cpu()
    if rgb.dtype != torch.uint8:
        rgb = (rgb.float().clamp(0.0, 1.0) * 255.0).round().to(torch.uint8)
    return rgb.permute(1, 2, 0).contiguous().numpy()


def save_png(path: str | Path, rgb: Tensor) -> None:
    """Write a ``3,H,W`` image (float in [0, 1] or uint8) as an 8-bit RGB PNG.

    The file appears atomically (temp file + rename in the same folder), so a reader or an interrupted
    run never sees a truncated PNG. Parent folders are created.
    """
    image = Image.fromarray(to_uint8(rgb))
    with atomic_open(path) as handle:
        image.save(handle, format="PNG")

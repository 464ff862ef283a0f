"""undemon.viz: colour maps, error maps, grids and PNG writing, checked against hand-computed values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from torch import Tensor

from undemon.viz import (
    _LUTS,
    CMAPS,
    colorize,
    error_map,
    make_grid,
    per_sample_percentile,
    save_png,
    to_uint8,
)

# matplotlib's colour maps at 0, 1/9, ..., 1 (``matplotlib.colormaps[name](k / 9)[:3]``, matplotlib 3.x,
# rounded to 3 decimals): an independent reference, so a wrong, reversed or shifted table fails.
MATPLOTLIB = {
    "magma": [
        (0.001, 0.000, 0.014), (0.093, 0.060, 0.239), (0.265, 0.060, 0.462), (0.445, 0.123, 0.507),
        (0.620, 0.184, 0.498), (0.805, 0.250, 0.442), (0.944, 0.378, 0.365), (0.992, 0.588, 0.406),
        (0.996, 0.791, 0.553), (0.987, 0.991, 0.750),
    ],
    "turbo": [
        (0.190, 0.072, 0.232), (0.273, 0.380, 0.840), (0.214, 0.659, 0.980), (0.103, 0.896, 0.715),
        (0.443, 0.996, 0.373), (0.786, 0.936, 0.203), (0.980, 0.730, 0.222), (0.962, 0.411, 0.093),
        (0.791, 0.164, 0.014), (0.480, 0.016, 0.011),
    ],
}  # fmt: skip
# The module's tables are matplotlib's 256 entries; the reference above is rounded to 3 decimals.
MATPLOTLIB_TOLERANCE = 0.0015


def _colour(value: float, cmap: str = "magma") -> Tensor:
    return colorize(torch.tensor([[value]]), vmin=0.0, vmax=1.0, cmap=cmap)[:, 0, 0]


@pytest.mark.parametrize("cmap", CMAPS)
def test_colorize_ends_and_entries_follow_the_table(cmap: str) -> None:
    table = torch.tensor(_LUTS[cmap])
    assert table.shape == (256, 3)
    # vmin, vmax, inside entry 0, the start of entry 1, just below the top entry.
    x = torch.tensor([[0.0, 1.0, 0.5 / 256, 1 / 256, 255.5 / 256]])
    rgb = colorize(x, vmin=0.0, vmax=1.0, cmap=cmap)
    assert rgb.shape == (3, 1, 5)
    torch.testing.assert_close(rgb[:, 0, 0], table[0])
    torch.testing.assert_close(rgb[:, 0, 1], table[-1])
    torch.testing.assert_close(rgb[:, 0, 2], table[0])  # no interpolation between entries
    torch.testing.assert_close(rgb[:, 0, 3], table[1])
    torch.testing.assert_close(rgb[:, 0, 4], table[-1])


@pytest.mark.parametrize("cmap", CMAPS)
def test_colorize_follows_matplotlib(cmap: str) -> None:
    positions = torch.arange(10.0) / 9
    rgb = colorize(positions[None], vmin=0.0, vmax=1.0, cmap=cmap)
    expected = torch.tensor(MATPLOTLIB[cmap]).T[:, None, :]
    torch.testing.assert_close(rgb, expected, atol=MATPLOTLIB_TOLERANCE, rtol=0)
    # Values outside [vmin, vmax] clip to the end colours.
    torch.testing.assert_close(_colour(-3.0, cmap), rgb[:, 0, 0])
    torch.testing.assert_close(_colour(7.0, cmap), rgb[:, 0, -1])


def test_magma_gets_brighter_with_the_value() -> None:
    # Dark = small, bright = large is what makes a disparity image readable.
    rgb = colorize(torch.linspace(0, 1, 50)[None], vmin=0.0, vmax=1.0)
    brightness = rgb.sum(0)[0]
    assert torch.all(brightness[1:] >= brightness[:-1])


def test_colorize_default_range_is_min_to_95th_percentile_per_sample() -> None:
    # 100 values 0..99 plus an outlier; sample 2 is sample 1 scaled by 10.
    base = torch.cat([torch.arange(100.0), torch.tensor([1e6])]).reshape(1, 1, 1, 101)
    rgb = colorize(torch.cat([base, 10 * base]))
    assert rgb.shape == (2, 3, 1, 101)
    # Each sample is normalised on its own, so a scaled copy looks identical.
    torch.testing.assert_close(rgb[0], rgb[1])
    # Nearest rank: the 96th smallest of the 101 values is 95.
    assert per_sample_percentile(base, 95.0).tolist() == [95.0]
    top = _colour(1.0)
    # Values below the 95th percentile are not crushed to black by the outlier, values above clip.
    torch.testing.assert_close(rgb[0, :, 0, 95], top)
    torch.testing.assert_close(rgb[0, :, 0, -1], top)
    assert rgb[0, :, 0, 50].sum() > 0.5 and not torch.allclose(rgb[0, :, 0, 94], top)


def test_colorize_per_sample_tensor_bounds_and_constant_image() -> None:
    x = torch.full((2, 1, 2, 2), 3.0)
    rgb = colorize(x, vmin=torch.tensor([0.0, 3.0]), vmax=torch.tensor([3.0, 3.0]))
    torch.testing.assert_close(rgb[0], _colour(1.0)[:, None, None].expand(3, 2, 2))
    # A zero range does not divide by zero: the image maps to the first colour.
    torch.testing.assert_close(rgb[1], _colour(0.0)[:, None, None].expand(3, 2, 2))
    assert torch.isfinite(colorize(torch.zeros(4, 4))).all()


def test_colorize_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="unknown colour map"):
        colorize(torch.zeros(2, 2), cmap="jet")
    with pytest.raises(ValueError, match="B,1,H,W"):
        colorize(torch.zeros(1, 3, 2, 2))
    with pytest.raises(ValueError, match="percentile"):
        colorize(torch.zeros(2, 2), percentile=101)
    with pytest.raises(ValueError, match="B=2"):
        colorize(torch.zeros(2, 1, 2, 2), vmax=torch.ones(3))


def test_error_map_is_mean_absolute_difference_over_channels() -> None:
    a = torch.zeros(1, 3, 1, 2)
    b = torch.tensor([0.3, -0.6, 0.9]).reshape(1, 3, 1, 1).expand(1, 3, 1, 2)
    torch.testing.assert_close(error_map(a, b), torch.full((1, 1, 1, 2), 0.6))
    with pytest.raises(ValueError):
        error_map(a, torch.zeros(1, 3, 2, 2))


def test_make_grid_places_rows_and_columns() -> None:
    h, w, p = 2, 3, 1
    rows = [
        torch.full((4, 3, h, w), 0.1 * r) + 0.01 * torch.arange(4.0).reshape(4, 1, 1, 1) for r in range(2)
    ]
    grid = make_grid(rows, max_images=3, padding=p, pad_value=1.0)
    assert grid.shape == (3, 2 * h + 3 * p, 3 * w + 4 * p)
    for r in range(2):
        for c in range(3):
            top, left = p + r * (h + p), p + c * (w + p)
            tile = grid[:, top : top + h, left : left + w]
            torch.testing.assert_close(tile, torch.full_like(tile, 0.1 * r + 0.01 * c))
    # The border and the gaps are padding.
    assert torch.all(grid[:, 0] == 1.0) and torch.all(grid[:, :, p + w] == 1.0)


def test_make_grid_rejects_mismatched_rows() -> None:
    with pytest.raises(ValueError, match="row 1"):
        make_grid([torch.zeros(2, 3, 4, 4), torch.zeros(2, 3, 4, 5)])
    with pytest.raises(ValueError, match="row 0"):
        make_grid([torch.zeros(2, 1, 4, 4)])
    with pytest.raises(ValueError):
        make_grid([])


def test_save_png_round_trips_and_leaves_no_temp_file(tmp_path: Path) -> None:
    rgb = torch.rand(3, 5, 7)
    path = tmp_path / "sub" / "img.png"
    save_png(path, rgb)
    loaded = np.asarray(Image.open(path))
    assert loaded.shape == (5, 7, 3) and loaded.dtype == np.uint8
    np.testing.assert_array_equal(loaded, to_uint8(rgb))
    np.testing.assert_array_equal(to_uint8(rgb)[0, 0], (rgb[:, 0, 0] * 255).round().to(torch.uint8).numpy())
    assert [p.name for p in path.parent.iterdir()] == ["img.png"]
    # uint8 input is written as is.
    save_png(path, torch.full((3, 2, 2), 7, dtype=torch.uint8))
    assert np.asarray(Image.open(path)).max() == 7


@pytest.mark.parametrize("cmap", CMAPS)
def test_colour_maps_are_matplotlibs_exact_tables(cmap: str) -> None:
    """colorize gives matplotlib's colours for the same normalised values (its 256-entry table, looked up
    without interpolation), including both ends and entry boundaries."""
    matplotlib = pytest.importorskip("matplotlib")
    values = torch.cat(
        [torch.rand(4000, generator=torch.Generator().manual_seed(0)), torch.arange(257) / 256]
    )
    ours = colorize(values.reshape(1, 1, 1, -1), vmin=0.0, vmax=1.0, cmap=cmap)[0, :, 0].T.numpy()
    reference = matplotlib.colormaps[cmap](values.numpy())[:, :3]
    np.testing.assert_allclose(ours, reference, atol=1e-7, rtol=0)

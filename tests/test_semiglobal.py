"""Semi-global matching of a stereo pair (undemon.semiglobal): known answers on synthetic pairs."""

from __future__ import annotations

import torch

from undemon.config import SemiglobalConfig
from undemon.semiglobal import (
    aggregate,
    background_fill,
    consistent,
    cost_volume,
    semiglobal_disparity,
    winner,
)
from undemon.terms import Photometric

PHOTOMETRIC = Photometric(0.85, 0.45, 1e-3)


def texture(h: int, w: int, seed: int = 0) -> torch.Tensor:
    """``1,3,h,w`` smooth random texture in [0, 1] (every window distinct)."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, h // 4 + 1, w // 4 + 1, generator=g)
    fine = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    return (0.7 * fine + 0.3 * torch.rand(1, 3, h, w, generator=g)).clamp(0, 1)


def shifted_pair(h: int, w: int, shift: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A fronto-parallel pair: left(x) = right(x - shift), i.e. left disparity ``shift`` px everywhere."""
    scene = texture(h, w + shift)
    return scene[..., :w], scene[..., shift:]


def test_cost_volume_is_lowest_at_the_true_disparity() -> None:
    left, right = shifted_pair(24, 40, 5)
    cost = cost_volume(left, right, 9, 5, PHOTOMETRIC)
    assert cost.shape == (9, 24, 40)
    # Where the match is inside the right image (x >= 5), disparity 5 wins.
    assert (cost[:, 2:-2, 7:-2].argmin(dim=0) == 5).all()


def test_winner_refines_to_the_parabola_vertex() -> None:
    d = torch.arange(7, dtype=torch.float64).view(7, 1, 1)
    cost = ((d - 2.3) ** 2).expand(7, 2, 3).clone()
    torch.testing.assert_close(winner(cost), torch.full((2, 3), 2.3, dtype=torch.float64))
    # At the range's edge there is no second neighbour: the integer disparity.
    cost = (d - 0.0) ** 2
    assert winner(cost.expand(7, 1, 1)).item() == 0.0


def test_aggregation_fills_a_row_whose_own_cost_is_ambiguous() -> None:
    cost = torch.rand(6, 5, 8, generator=torch.Generator().manual_seed(0))
    cost[:, :, :] = torch.where(torch.arange(6).view(6, 1, 1) == 3, 0.0, 1.0)
    cost[:, 2, :] = 0.5  # no preference on row 2: its neighbours' disparity 3 wins through the paths
    assert (winner(aggregate(cost, 0.05, 0.4)).round() == 3).all()


def test_left_right_check_hand_values() -> None:
    left = torch.tensor([[1.0, 1.0, 4.0, 4.0, 1.0, 1.0]])
    right = torch.tensor([[1.0, 4.0, 4.0, 1.0, 3.0, 1.0]])
    # Columns 0, 2, 3: the match (x - d < 0) leaves the right image; column 5 sees the right view's 3.
    assert consistent(left, right).tolist() == [[False, True, False, False, True, False]]
    assert consistent(left, right, tolerance=2.0).tolist() == [[False, True, False, False, True, True]]


def test_background_fill_takes_the_farther_nearest_neighbour() -> None:
    disp = torch.tensor([[5.0, 3.0, 7.0, 7.0, 2.0, 6.0]])
    valid = torch.tensor([[False, True, False, False, True, True]])
    fallback = torch.full_like(disp, 9.0)
    # Column 0: only a right neighbour (3); columns 2, 3: min(3, 2) = 2, the background.
    assert background_fill(disp, valid, fallback).tolist() == [[3.0, 3.0, 2.0, 2.0, 2.0, 6.0]]
    assert (background_fill(disp, torch.zeros_like(valid), fallback) == 9.0).all()


def test_a_shifted_pair_is_matched_to_the_pixel_with_the_strip_filled() -> None:
    h, w, shift = 32, 64, 6
    left, right = shifted_pair(h, w, shift)
    settings = SemiglobalConfig(max_disp=12 / w)
    disp = semiglobal_disparity(left, right, torch.full((4, 4), 0.2), settings, PHOTOMETRIC)
    assert disp.shape == (h, w)
    error = (disp * w - shift).abs()
    # Where the match is inside the right image, within 0.1 px; the out-of-view strip (x < shift), filled
    # from its right-hand neighbour, within 0.5 px.
    assert (error[:, shift + 2 :] < 0.1).all(), error[:, shift + 2 :].max()
    assert (error < 0.5).all(), error.max()

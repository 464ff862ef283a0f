"""Augmenter: known answers for swap-flip, crop intrinsics, colour formula, per-sample draws."""

from __future__ import annotations

import re

import pytest
import torch

from undemon.config import AugmentConfig, to_dataclass
from undemon.data.augment import Augmenter, AugmentParams
from undemon.errors import ConfigError

H, W = 16, 24


def make_batch(b: int = 2, s: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[20.0, 0, 11.0], [0, 20.0, 7.5], [0, 0, 1]]).expand(b, 3, 3).clone()
    return {
        "left": torch.rand(b, 3, H, W, generator=g),
        "right": torch.rand(b, 3, H, W, generator=g),
        "sources": torch.rand(b, s, 3, H, W, generator=g),
        "sources_right": torch.rand(b, s, 3, H, W, generator=g),
        "K": K,
        "baseline": torch.full((b,), 0.54),
        "index": torch.arange(b),
    }


def params(b: int, flip=False, crop=None, color=None) -> AugmentParams:
    """Fixed draws: ``crop`` = (x0, y0, cw, ch) box, ``color`` = (gamma, brightness, (c_r, c_g, c_b))."""
    return AugmentParams(
        flip=torch.full((b,), flip),
        crop=torch.full((b,), crop is not None),
        box=torch.tensor([crop or (0, 0, W, H)] * b),
        color=torch.full((b,), color is not None),
        gamma=torch.full((b,), color[0] if color else 1.0),
        brightness=torch.full((b,), color[1] if color else 1.0),
        color_scale=torch.tensor([color[2] if color else (1.0, 1.0, 1.0)] * b),
    )


def only(**probabilities: float) -> Augmenter:
    base = {"flip_p": 0.0, "crop_p": 0.0, "color_p": 0.0}
    return Augmenter(AugmentConfig(**{**base, **probabilities}))


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)


def test_zero_probabilities_and_disabled_are_identity() -> None:
    batch = make_batch()
    assert_same(only()(batch, torch.Generator().manual_seed(1)), batch)
    assert_same(Augmenter(AugmentConfig(enabled=False, flip_p=1, crop_p=1, color_p=1))(batch), batch)


def test_swap_flip_keeps_disparity_convention() -> None:
    # A scene with constant disparity d px: left(x) = T(x), right(x) = T(x + d) (left column x shows up at
    # x - d in the right image).
    d = 3
    texture = torch.rand(1, 3, H, W + d, generator=torch.Generator().manual_seed(2))
    batch = make_batch(1)
    batch["left"], batch["right"] = texture[..., :W], texture[..., d:]
    out = only().apply_params(batch, params(1, flip=True))
    # After the swap-flip the new pair has the same positive disparity: new_left(x) = new_right(x - d).
    torch.testing.assert_close(out["left"][..., d:], out["right"][..., : W - d], rtol=0, atol=0)
    torch.testing.assert_close(out["left"], batch["right"].flip(-1))
    torch.testing.assert_close(out["right"], batch["left"].flip(-1))
    torch.testing.assert_close(out["sources"], batch["sources_right"].flip(-1))
    torch.testing.assert_close(out["sources_right"], batch["sources"].flip(-1))
    assert out["K"][0, 0, 2].item() == W - 1 - 11.0
    assert out["K"][0, 0, 0].item() == 20.0 and out["K"][0, 1, 2].item() == 7.5
    assert batch["K"][0, 0, 2].item() == 11.0  # input untouched


def test_crop_intrinsics_project_points_onto_their_content() -> None:
    # Images that encode their own pixel coordinates: channel 0 = x, channel 1 = y (bilinear resampling
    # reproduces linear ramps exactly away from the border).
    ys, xs = torch.meshgrid(
        torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij"
    )
    ramp = torch.stack([xs, ys, torch.zeros_like(xs)])[None]
    batch = make_batch(1)
    batch["left"] = ramp.clone()
    box = (5, 3, 15, 10)  # x0, y0, cw, ch
    out = only().apply_params(batch, params(1, crop=box))
    K, K_crop = batch["K"][0].double(), out["K"][0].double()
    assert K_crop[0, 0].item() == pytest.approx(20.0 * W / 15)
    assert K_crop[0, 2].item() == pytest.approx((11.0 - 5 + 0.5) * W / 15 - 0.5)
    assert K_crop[1, 2].item() == pytest.approx((7.5 - 3 + 0.5) * H / 10 - 0.5)
    for u, v in [(4, 4), (12, 8), (20, 11)]:
        # Back-project output pixel (u, v) at some depth, project with the original K: the content the
        # crop put at (u, v) must come from exactly that original position.
        point = 7.3 * torch.linalg.solve(K_crop, torch.tensor([u, v, 1.0], dtype=torch.float64))
        x, y, z = K @ point
        assert out["left"][0, 0, v, u].item() == pytest.approx((x / z).item(), abs=1e-4)
        assert out["left"][0, 1, v, u].item() == pytest.approx((y / z).item(), abs=1e-4)


def test_colour_formula_with_fixed_factors() -> None:
    batch = make_batch(2)
    out = only().apply_params(batch, params(2, color=(1.1, 1.3, (0.9, 1.0, 1.15))))
    scale = torch.tensor([0.9, 1.0, 1.15]).view(1, 3, 1, 1)
    torch.testing.assert_close(out["left"], (batch["left"] ** 1.1 * 1.3 * scale).clamp(0, 1))
    torch.testing.assert_close(out["sources"], (batch["sources"] ** 1.1 * 1.3 * scale[:, None]).clamp(0, 1))
    assert out["left"].max().item() == 1.0  # brightness 1.3 saturates: clipped
    torch.testing.assert_close(out["K"], batch["K"])


def test_same_draw_for_all_images_of_a_sample_and_different_draws_per_sample() -> None:
    image = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(4))
    b = 6
    batch = make_batch(b)
    for key in ("left", "right"):
        batch[key] = image.expand(b, -1, -1, -1).clone()
    for key in ("sources", "sources_right"):
        batch[key] = image[:, None].expand(b, 2, -1, -1, -1).clone()
    augmenter = Augmenter(AugmentConfig(flip_p=1.0, crop_p=1.0, color_p=1.0))
    out = augmenter(batch, torch.Generator().manual_seed(5))
    for i in range(b):
        for view in (out["right"][i], out["sources"][i, 0], out["sources"][i, 1], out["sources_right"][i, 1]):
            torch.testing.assert_close(view, out["left"][i], rtol=0, atol=0)
    assert not torch.allclose(out["left"][0], out["left"][1])
    assert len({tuple(k.flatten().tolist()) for k in out["K"]}) == b


def test_seeded_draws_are_reproducible_and_stream_independent_of_probabilities() -> None:
    batch = make_batch(4)
    a = Augmenter()(batch, torch.Generator().manual_seed(7))
    b = Augmenter()(batch, torch.Generator().manual_seed(7))
    assert_same(a, b)
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    only().sample_params(4, H, W, g1)
    Augmenter(AugmentConfig(flip_p=1, crop_p=1, color_p=1)).sample_params(4, H, W, g2)
    assert torch.equal(torch.rand(3, generator=g1), torch.rand(3, generator=g2))


def test_sampled_boxes_stay_inside_and_follow_the_scale() -> None:
    p = Augmenter(AugmentConfig(crop_scale=(0.8, 1.0))).sample_params(
        500, H, W, torch.Generator().manual_seed(0)
    )
    x0, y0, cw, ch = p.box.unbind(1)
    assert (x0 >= 0).all() and (y0 >= 0).all() and (x0 + cw <= W).all() and (y0 + ch <= H).all()
    assert (cw >= round(0.8 * W)).all() and (ch >= round(0.8 * H)).all()
    assert 0.4 < p.flip.float().mean() < 0.6 and 0.4 < p.crop.float().mean() < 0.6
    assert (p.gamma >= 0.8).all() and (p.gamma <= 1.2).all() and (p.brightness >= 0.5).all()


def test_batch_without_sources_and_any_batch_size() -> None:
    for b in (1, 3):
        batch = make_batch(b)
        del batch["sources"], batch["sources_right"]
        out = Augmenter(AugmentConfig(flip_p=1, crop_p=1, color_p=1))(batch)
        assert out["left"].shape == (b, 3, H, W) and "sources" not in out


def test_rejects_gt_and_half_snippets() -> None:
    batch = make_batch(1)
    with pytest.raises(ValueError, match="gt_depth"):
        Augmenter()({**batch, "gt_depth": [torch.zeros(4, 4)]})
    del batch["sources_right"]
    with pytest.raises(ValueError, match="must come together"):
        Augmenter()(batch)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"flip_p": 1.5}, "data.augment.flip_p"),
        ({"gamma": (1.2, 0.8)}, "data.augment.gamma"),
        ({"crop_scale": (0.5, 1.2)}, "data.augment.crop_scale"),
    ],
)
def test_config_validation(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(key)):
        Augmenter(AugmentConfig(**kwargs))
    with pytest.raises(ConfigError, match=re.escape("data.augment.flipp")):
        to_dataclass({"flipp": 0.5}, AugmentConfig, "data.augment")

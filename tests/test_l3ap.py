"""The two forms of the temporal loss L3ap and the drive-end flags (``source_valid``) of a batch."""

from __future__ import annotations

import functools

import pytest
import torch
from model_configs import model_config

from undemon.errors import ConfigError
from undemon.geometry import image_pyramid
from undemon.losses import appearance_loss
from undemon.model import UnDEMoN

H, W = 64, 64


@functools.cache
def _model(l3ap: str, num_frames: int) -> UnDEMoN:
    torch.manual_seed(0)
    # No DISNet: L3ap does not depend on it, and the tests run twice as fast without it.
    cfg = model_config(
        "d_dis_p",
        "model.nets=[dispnet,posenet]",
        "~model.loss.terms.L2ap",
        f"model.loss.terms.L3ap.form={l3ap}",
        init_disp=0.03,
    )
    return UnDEMoN(cfg, height=H, width=W, num_frames=num_frames)


def make_model(l3ap: str = "paper", num_frames: int = 3) -> UnDEMoN:
    """A shared model per form (tests that patch PoseNet restore it through ``fixed_poses``)."""
    model = _model(l3ap, num_frames)
    model.zero_grad(set_to_none=True)
    model.posenet.__dict__.pop("forward", None)
    return model


def make_batch(b: int = 2, n_src: int = 2, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[0.58 * W, 0.0, W / 2], [0.0, 1.92 * H, H / 2], [0.0, 0.0, 1.0]])
    left = torch.rand(b, 3, H, W, generator=g)
    # Sources close to the target, so the warp is mostly inside the image and the terms are distinct.
    sources = (left[:, None] + 0.1 * torch.rand(b, n_src, 3, H, W, generator=g)).clamp(0, 1)
    return {
        "left": left,
        "right": torch.rand(b, 3, H, W, generator=g),
        "sources": sources,
        "K": K.expand(b, 3, 3).clone(),
        "baseline": torch.full((b,), 0.54),
        "index": torch.arange(b),
    }


def l3ap(model: UnDEMoN, batch: dict) -> torch.Tensor:
    with torch.no_grad():
        return model.compute_losses(batch)[1]["L3ap"]


def reference_l3ap(model: UnDEMoN, batch: dict, sources: list[int], masked: bool) -> torch.Tensor:
    """L3ap recomputed from the pieces: Σ_scales Σ_sources appearance(I_t, warp(source)) (+ mask)."""
    with torch.no_grad():
        inputs = model.loss_inputs(batch)
        targets = image_pyramid(batch["left"], inputs.num_scales)
        total = torch.zeros(())
        for s in range(inputs.num_scales):
            w_s, v_s = inputs.temporal(s)
            for i in sources:
                total = total + appearance_loss(targets[s], w_s[:, i], mask=v_s[:, i] if masked else None)
    return total


def test_the_paper_form_is_the_shipped_one_and_uses_t_plus_1_unmasked() -> None:
    assert model_config("d_dis_p").loss.terms["L3ap"]["form"] == "paper"
    model, batch = make_model(), make_batch()
    paper = l3ap(model, batch)
    # Sources are ordered t-1, t+1: the paper's term is source 1 alone, every pixel averaged.
    torch.testing.assert_close(paper, reference_l3ap(model, batch, [1], masked=False))
    assert not torch.allclose(paper, reference_l3ap(model, batch, [1], masked=True))
    # The t-1 image enters the paper's term only through PoseNet's input: with the poses held fixed,
    # blanking it changes nothing.
    poses = 0.01 * torch.ones(2, 2, 6)
    model.posenet.forward = lambda x: poses  # type: ignore[method-assign]
    fixed = l3ap(model, batch)
    changed = dict(batch, sources=batch["sources"].clone())
    changed["sources"][:, 0] = 0.0
    torch.testing.assert_close(l3ap(model, changed), fixed)


def test_the_masked_form_sums_every_source_over_valid_pixels() -> None:
    model, batch = make_model("all_sources_masked"), make_batch()
    value = l3ap(model, batch)
    torch.testing.assert_close(value, reference_l3ap(model, batch, [0, 1], masked=True))
    poses = 0.01 * torch.ones(2, 2, 6)
    model.posenet.forward = lambda x: poses  # type: ignore[method-assign]
    value = l3ap(model, batch)
    changed = dict(batch, sources=batch["sources"].clone())
    changed["sources"][:, 0] = 0.0
    assert not torch.allclose(l3ap(model, changed), value)


def test_two_frame_snippets_have_the_one_source_t_plus_1() -> None:
    model, batch = make_model(num_frames=2), make_batch(n_src=1)
    torch.testing.assert_close(l3ap(model, batch), reference_l3ap(model, batch, [0], masked=False))


@pytest.mark.parametrize("form", ["paper", "all_sources_masked"])
def test_a_source_filled_at_a_drive_end_adds_nothing(form: str) -> None:
    model, batch = make_model(form), make_batch(b=2)
    only_first = {k: v[:1] for k, v in batch.items()}
    # Sample 1's t+1 (and t-1) were filled: the term is sample 0's alone.
    flagged = dict(batch, source_valid=torch.tensor([[True, True], [False, False]]))
    torch.testing.assert_close(l3ap(model, flagged), l3ap(model, only_first), rtol=1e-5, atol=1e-7)
    # All real sources flagged True give the plain term.
    every = dict(batch, source_valid=torch.ones(2, 2, dtype=torch.bool))
    torch.testing.assert_close(l3ap(model, every), l3ap(model, batch), rtol=1e-5, atol=1e-7)


def test_the_paper_form_ignores_a_filled_t_minus_1() -> None:
    model, batch = make_model("paper"), make_batch(b=2)
    first_frame = dict(batch, source_valid=torch.tensor([[False, True], [False, True]]))
    torch.testing.assert_close(l3ap(model, first_frame), l3ap(model, batch), rtol=1e-5, atol=1e-7)
    masked = make_model("all_sources_masked")
    only_next = reference_l3ap(masked, batch, [1], masked=True)
    torch.testing.assert_close(l3ap(masked, first_frame), only_next, rtol=1e-5, atol=1e-7)


def test_a_batch_without_any_real_source_trains_without_a_temporal_term() -> None:
    model, batch = make_model(), make_batch(b=2)
    batch["source_valid"] = torch.zeros(2, 2, dtype=torch.bool)
    total, logs = model.compute_losses(batch)
    assert float(logs["L3ap"]) == 0.0
    total.backward()
    grads = [p.grad for p in model.dispnet.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_an_unknown_form_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"model\.loss\.terms\.L3ap'.*form must be one of"):
        UnDEMoN(model_config("d_dis_p", "model.loss.terms.L3ap.form=t+1"), height=H, width=W, num_frames=3)

"""Loss terms (undemon.terms): the shipped list gives the numbers of the hand-written loss it replaced, a
term is built, weighted and checked from its config node."""

from __future__ import annotations

import pytest
import torch
from model_configs import model_config

import undemon.nets.layers
import undemon.nets.posenet
from undemon.errors import ConfigError
from undemon.model import UnDEMoN
from undemon.terms import build_terms

H, W = 64, 96

#: ``compute_losses`` logs and the summed |gradient| per net of the loss the terms replaced (the inline
#: ``UnDEMoN.compute_losses`` of commit df724b3), on `fixed_batch` with weights seeded 0 and
#: ``init_disp=0.03``; printed by running that commit on the same batch.
BEFORE = {
    "d": (
        {"L1ap": 0.3404967188835144, "Lds": 0.0017281185137107968, "Llr": 0.007955647073686123,
         "recon_bis": 0.05865960940718651, "total": 0.3501804769039154},
        {"dispnet": 92.10652160644531},
    ),
    "d_dis": (
        {"L1ap": 0.3404967188835144, "Lds": 0.0017281185137107968, "Llr": 0.007955647073686123,
         "recon_bis": 0.05865960940718651, "recon_dis": 0.5265344977378845, "L2ap": 4.341333389282227,
         "total": 4.691514015197754},
        {"dispnet": 92.13026428222656, "disnet": 378.9364929199219},
    ),
    "d_dis_p": (
        {"L1ap": 0.3404967188835144, "Lds": 0.0017281185137107968, "Llr": 0.007955647073686123,
         "recon_bis": 0.05865960940718651, "recon_dis": 0.5265344977378845, "L2ap": 4.341333389282227,
         "L3ap": 0.28776049613952637, "total": 4.979274749755859},
        {"dispnet": 92.1216049194336, "disnet": 378.9364929199219, "posenet": 250.986328125},
    ),
    "d_masked": (
        {"L1ap": 0.18362024426460266, "Lds": 0.0017281185137107968, "Llr": 0.007955647073686123,
         "recon_bis": 0.04351206123828888, "total": 0.19330400228500366},
        {"dispnet": 96.19026184082031},
    ),
    "d_dis_p_all_sources": (
        {"L1ap": 0.3404967188835144, "Lds": 0.0017281185137107968, "Llr": 0.007955647073686123,
         "recon_bis": 0.05865960940718651, "recon_dis": 0.5265344977378845, "L2ap": 4.341333389282227,
         "L3ap": 0.5710185170173645, "total": 5.262532711029053},
        {"dispnet": 92.20442962646484, "disnet": 378.9364929199219, "posenet": 564.5964965820312},
    ),
}  # fmt: skip
#: What DISNet changed since (issue #28: it takes an unambiguous, scaled disparity and refines the bilinear
#: warp, `DISNet.sample`): L2ap, recon_dis and the total of the cases with DISNet, and the gradients of
#: DispNet (which L2ap reaches) and DISNet, printed by running this commit on the same batch; the other
#: terms' values and PoseNet's gradient are still those of :data:`BEFORE`.
DISNET_NOW = {
    "d_dis": ({"L2ap": 0.8926288485527039, "recon_dis": 0.17608897387981415, "total": 1.2428091764450073},
              {"dispnet": 104.77859497070312, "disnet": 1404.6351318359375}),
    "d_dis_p": ({"L2ap": 0.8926288485527039, "recon_dis": 0.17608897387981415, "total": 1.5305697917938232},
                {"dispnet": 104.7698745727539, "disnet": 1404.6351318359375}),
    "d_dis_p_all_sources": (
        {"L2ap": 0.8926288485527039, "recon_dis": 0.17608897387981415, "total": 1.8138282299041748},
        {"dispnet": 104.84664916992188, "disnet": 1404.6351318359375}),
}  # fmt: skip
CASES = {
    "d": ("d", ()),
    "d_dis": ("d_dis", ()),
    "d_dis_p": ("d_dis_p", ()),
    "d_masked": ("d", ("model.loss.terms.L1ap.mask_out_of_view=true",)),
    "d_dis_p_all_sources": ("d_dis_p", ("model.loss.terms.L3ap.form=all_sources_masked",)),
}


def fixed_batch() -> dict:
    """Two textured frames, the right view shifted by 3 px, two noisy temporal sources, one filled."""
    g = torch.Generator().manual_seed(7)
    b = 2
    K = torch.tensor([[0.58 * W, 0.0, W / 2], [0.0, 1.92 * H, H / 2], [0.0, 0.0, 1.0]])
    x = torch.linspace(0, 12, W).view(1, 1, 1, W)
    y = torch.linspace(0, 7, H).view(1, 1, H, 1)
    base = 0.5 + 0.3 * torch.sin(x + 0.5 * y + torch.arange(3).view(1, 3, 1, 1))
    left = (base + 0.1 * torch.rand(b, 3, H, W, generator=g)).clamp(0, 1)
    right = torch.roll(left, shifts=-3, dims=-1) * 0.95 + 0.05 * torch.rand(b, 3, H, W, generator=g)
    sources = (left.unsqueeze(1) + 0.05 * torch.randn(b, 2, 3, H, W, generator=g)).clamp(0, 1)
    return {
        "left": left,
        "right": right,
        "sources": sources,
        "K": K.expand(b, 3, 3).clone(),
        "baseline": torch.full((b,), 0.54),
        "index": torch.arange(b),
        "source_valid": torch.tensor([[True, True], [False, True]]),
    }


def _xavier_everywhere(module: torch.nn.Module) -> None:
    for layer in module.modules():
        if isinstance(layer, (torch.nn.Conv2d, torch.nn.ConvTranspose2d, torch.nn.Linear)):
            torch.nn.init.xavier_uniform_(layer.weight)
            if layer.bias is not None:
                torch.nn.init.zeros_(layer.bias)


@pytest.fixture
def nets_of_before(monkeypatch: pytest.MonkeyPatch) -> None:
    """The nets as the code of :data:`BEFORE` built them (Xavier-uniform everywhere, the image uncentred),
    drawing the same random numbers from the same seed: the terms are under test here, not the
    initialisation that issue #22 changed."""
    for module in (undemon.nets.layers, undemon.nets.posenet):
        monkeypatch.setattr(module, "init_weights", _xavier_everywhere)
        monkeypatch.setattr(module, "normalize_image", lambda x: x)


@pytest.mark.usefixtures("nets_of_before")
@pytest.mark.parametrize("case", list(CASES))
def test_the_shipped_terms_give_the_numbers_of_the_loss_they_replaced(case: str) -> None:
    name, overrides = CASES[case]
    torch.manual_seed(0)
    model = UnDEMoN(model_config(name, *overrides, init_disp=0.03), height=H, width=W, num_frames=3)
    total, logs = model.compute_losses(fixed_batch())
    total.backward()
    now_logs, now_grads = DISNET_NOW.get(case, ({}, {}))
    expected_logs, expected_grads = {**BEFORE[case][0], **now_logs}, {**BEFORE[case][1], **now_grads}
    assert set(logs) == set(expected_logs)
    for key, value in expected_logs.items():
        assert float(logs[key]) == pytest.approx(value, rel=2e-6, abs=1e-9), key
    for net, module in model.nets().items():
        grad = float(sum(p.grad.abs().sum() for p in module.parameters()))
        assert grad == pytest.approx(expected_grads[net], rel=1e-5), net


@pytest.mark.usefixtures("nets_of_before")
def test_a_term_logs_its_weighted_value_and_adds_it_to_the_total() -> None:
    torch.manual_seed(0)
    base = UnDEMoN(model_config("d", init_disp=0.03), height=H, width=W, num_frames=1)
    torch.manual_seed(0)
    extra = UnDEMoN(
        model_config(
            "d",
            "+model.loss.terms.Lmean={_target_: undemon.terms.BilinearStereoAppearance,"
            " weight: 0.5, mask_out_of_view: true}",
            init_disp=0.03,
        ),
        height=H,
        width=W,
        num_frames=1,
    )
    batch = fixed_batch()
    total, _ = base.compute_losses(batch)
    total_extra, logs_extra = extra.compute_losses(batch)
    # The masked BIS term, weighted 0.5: half the L1ap of the masked model (weight 1).
    assert float(logs_extra["Lmean"]) == pytest.approx(0.5 * BEFORE["d_masked"][0]["L1ap"], rel=2e-6)
    torch.testing.assert_close(total_extra, total + logs_extra["Lmean"])


@pytest.mark.parametrize(
    ("nodes", "nets", "key", "message"),
    [
        ({}, ["dispnet"], "model.loss.terms", "no loss terms"),
        ({"L1ap": {"weight": 1.0}}, ["dispnet"], "model.loss.terms.L1ap", "_target_"),
        ({"L1ap": {"_target_": "undemon.terms.EdgeAwareSmoothness"}}, ["dispnet"], "L1ap.weight", "missing"),
        (
            {"L": {"_target_": "undemon.terms.EdgeAwareSmoothness", "weight": -1}},
            ["dispnet"],
            "L.weight",
            ">= 0",
        ),
        (
            {"L": {"_target_": "undemon.terms.Nope", "weight": 1}},
            ["dispnet"],
            "model.loss.terms.L",
            "cannot build",
        ),
        (
            {"L": {"_target_": "undemon.terms.BilinearStereoAppearance", "weight": 1, "typo": 1}},
            ["dispnet"],
            "model.loss.terms.L",
            "typo",
        ),
        (
            {"L2ap": {"_target_": "undemon.terms.DISNetAppearance", "weight": 1, "detach_disparity": False}},
            ["dispnet"],
            "L2ap",
            "disnet",
        ),
        (
            {"Lds": {"_target_": "undemon.terms.EdgeAwareSmoothness", "weight": 1}},
            ["dispnet", "disnet"],
            "model.nets",
            "no term",
        ),
    ],
)
def test_a_bad_term_node_is_a_config_error_naming_its_key(nodes, nets, key, message) -> None:
    with pytest.raises(ConfigError, match=message) as err:
        build_terms(nodes, nets)
    assert key in str(err.value)

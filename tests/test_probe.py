"""DISNet's disparity encoding (`DISNet.sample`) and the probes of `undemon.probe`, on known answers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from model_configs import CONF_DIR, model_dict
from torch import Tensor

import undemon.cli.probe as probe_cli
from undemon.geometry import warp_horizontal
from undemon.nets import DISNet, stereo_sample
from undemon.probe import disparity_sensitivity, sampler_shift

H, W = 32, 128


class IdealSampler(DISNet):
    """A DISNet that samples exactly: the bilinear sampler behind DISNet's interface."""

    def sample(self, source: Tensor, disp: Tensor, to_left: Tensor) -> list[Tensor]:
        sign = torch.where(to_left, -1.0, 1.0).view(-1, 1, 1, 1)
        return [warp_horizontal(source, sign * disp)]


def textured(b: int, seed: int = 0) -> Tensor:
    """Smooth random texture (a sum of sinusoids) with a horizontal structure to correlate against."""
    g = torch.Generator().manual_seed(seed)
    x = torch.arange(W, dtype=torch.float32).view(1, 1, 1, W)
    y = torch.arange(H, dtype=torch.float32).view(1, 1, H, 1)
    out = torch.zeros(b, 3, H, W)
    for _ in range(6):
        fx, fy, phase = torch.rand(3, generator=g) * torch.tensor([0.4, 0.2, 6.28])
        out = out + torch.sin(fx * x + fy * y + phase + torch.rand(b, 3, 1, 1, generator=g) * 6.28)
    return 0.5 + 0.08 * out


def stereo_pair(disparities: list[float]) -> tuple[Tensor, Tensor, Tensor]:
    """``(left, right, d)``: each sample's left view is its right image seen at a disparity that grows
    down the rows (from the sample's value to 1.5x), constant along each row, so both views are exact
    warps of each other but at their borders."""
    right = textured(len(disparities))
    rows = torch.linspace(1.0, 1.5, H).view(1, 1, H, 1)
    d = (torch.tensor(disparities).view(-1, 1, 1, 1) * rows).expand(-1, 1, H, W).contiguous()
    left = warp_horizontal(right, -d, padding_mode="border")
    return left, right, d


def test_an_ideal_sampler_is_exactly_as_sensitive_as_the_bilinear_one() -> None:
    left, right, d = stereo_pair([0.03, 0.08])
    result = disparity_sensitivity(IdealSampler(), left, right, d, d)
    assert result["dis"] == result["bis"]
    bis = result["bis"]
    assert bis["true"] < min(v for k, v in bis.items() if k != "true") * 0.5


def test_the_sensitivity_of_a_sampler_that_ignores_its_disparity_is_flat() -> None:
    left, right, d = stereo_pair([0.03, 0.08])
    net = DISNet(mirror=True, residual="source")
    for head in net.heads():
        torch.nn.init.zeros_(head.weight)
        torch.nn.init.zeros_(head.bias)
    dis = disparity_sensitivity(net, left, right, d, d)["dis"]
    assert len(set(dis.values())) == 1  # it returns its source whatever the disparity


@pytest.mark.parametrize("fraction", [0.0, 0.05, 0.1])
def test_sampler_shift_measures_the_shift_of_an_ideal_sampler(fraction: float) -> None:
    image = textured(2, seed=3)
    (row,) = sampler_shift(IdealSampler(), image, image, [fraction])
    assert row["disp_px"] == pytest.approx(fraction * W)
    assert row["shift_left_px"] == pytest.approx(fraction * W, abs=0.25)
    assert row["shift_right_px"] == pytest.approx(-fraction * W, abs=0.25)


class _Recorder(DISNet):
    """Keeps what the bare net was given; its heads return zeros."""

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:  # type: ignore[override]
        self.seen = x
        b, _, h, w = x.shape
        return tuple(x.new_zeros(b, 3, h // 2**s, w // 2**s) for s in range(4))  # type: ignore[return-value]


@pytest.mark.parametrize("mirror", [True, False])
def test_each_view_reaches_the_net_unambiguously(mirror: bool) -> None:
    left, right = textured(2, seed=1), textured(2, seed=2)
    d_l, d_r = torch.rand(2, 1, H, W) * 0.1, torch.rand(2, 1, H, W) * 0.1
    net = _Recorder(disp_gain=10.0, mirror=mirror, residual="none")
    stereo_sample(net, left, right, d_l, d_r)
    centred = lambda x: (x - 0.45) / 0.225
    image, disp = net.seen[:, :3], net.seen[:, 3:]
    if mirror:  # the left view is rebuilt from the mirrored right image and d_l: both are "shift by +d"
        torch.testing.assert_close(image[:2], centred(right.flip(-1)))
        torch.testing.assert_close(disp[:2], 10.0 * d_l.flip(-1))
    else:  # the signed shift of the bilinear sampler
        torch.testing.assert_close(image[:2], centred(right))
        torch.testing.assert_close(disp[:2], -10.0 * d_l)
    torch.testing.assert_close(image[2:], centred(left))
    torch.testing.assert_close(disp[2:], 10.0 * d_r)


@pytest.mark.parametrize("mirror", [True, False])
def test_a_residual_disnet_starts_at_its_source_at_every_scale(mirror: bool) -> None:
    left, right = textured(2, seed=1), textured(2, seed=2)
    net = DISNet(mirror=mirror, residual="source")
    for head in net.heads():
        torch.nn.init.zeros_(head.weight)
        torch.nn.init.zeros_(head.bias)
    d = torch.rand(2, 1, H, W) * 0.1
    with torch.no_grad():
        outputs = stereo_sample(net, left, right, d, d)
    torch.testing.assert_close(outputs[0], torch.cat((right, left)))
    torch.testing.assert_close(outputs[3], torch.nn.functional.avg_pool2d(torch.cat((right, left)), 8))


def test_a_plain_disnet_starts_at_the_mean_image() -> None:
    net = DISNet(residual="none")
    for head in net.heads():
        torch.nn.init.zeros_(head.weight)
    with torch.no_grad():
        out = stereo_sample(net, textured(1), textured(1), torch.zeros(1, 1, H, W), torch.zeros(1, 1, H, W))
    torch.testing.assert_close(out[0], torch.full((2, 3, H, W), 0.45))


def _checkpoint(tiny_dataset: Path, path: Path, legacy: bool = False) -> Path:
    """A d_dis checkpoint in train.py's layout whose data is the tiny world; ``legacy``: its hyperparameters
    as written before DISNet took its disparity through ``DISNet.sample``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from undemon.config import DataConfig, dataclass_to_dict, to_dataclass
    from undemon.model import UnDEMoN

    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("train", overrides=["model=d_dis", f"data.root={tiny_dataset}"])
    data = dataclass_to_dict(to_dataclass(OmegaConf.to_container(cfg.data, resolve=True), DataConfig, "data"))
    torch.manual_seed(0)
    model = UnDEMoN(
        model=model_dict("d_dis"), height=cfg.data.height, width=cfg.data.width, num_frames=1, data=data
    )
    hparams = dict(model.hparams)
    if legacy:
        hparams["model"] = {k: v for k, v in hparams["model"].items() if k != "disnet"}
        del hparams["model"]["loss"]["terms"]["L2ap"]["detach_disparity"]
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": hparams}, path)
    return path


@pytest.mark.parametrize("legacy", [False, True])
def test_the_probe_command_reports_a_checkpoint(
    tiny_dataset: Path, tmp_path: Path, legacy: bool, capsys
) -> None:
    ckpt = _checkpoint(tiny_dataset, tmp_path / "last.ckpt", legacy)
    args = [str(ckpt), "--split", "train", "--frames", "3", "--json", str(tmp_path / "probe.json")]
    assert probe_cli.main(args) == 0
    result = json.loads((tmp_path / "probe.json").read_text())
    assert result["frames"] == 3
    assert set(result["l1"]["dis"]) == {"true", "zero", "constant", "shuffled", "halved", "flipped"}
    width = torch.load(ckpt, weights_only=True)["hyper_parameters"]["width"]
    expected = [f * 0.3 * width for f in probe_cli.SHIFT_FRACTIONS]  # fractions of max_disp (0.3)
    assert [row["disp_px"] for row in result["shift"]] == pytest.approx(expected)
    assert "| shuffled |" in capsys.readouterr().out


def test_the_probe_command_refuses_a_model_without_disnet(tmp_path: Path, capsys) -> None:
    from undemon.model import UnDEMoN

    model = UnDEMoN(model=model_dict("d"), height=64, width=128, num_frames=1)
    torch.save(
        {"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, tmp_path / "d.ckpt"
    )
    assert probe_cli.main([str(tmp_path / "d.ckpt")]) == 1
    assert "no DISNet" in capsys.readouterr().err


@pytest.mark.slow
def test_after_a_short_fit_disnet_needs_the_true_disparity(tiny_dataset: Path) -> None:
    """150 steps of the default recipe's d_dis on one fixed batch (the tiny world's 4 training pairs at
    32x128), then the probe: DISNet's error must grow, relative to the true disparity's, by at least half
    as much as the bilinear sampler's when its disparities are shuffled or halved. Before DISNet took an
    unambiguous disparity (an unsigned channel for both views) it grew by 5 % where the sampler's grew
    by 60 % (docs/results.md §11)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from undemon.config import ModelConfig, to_dataclass
    from undemon.data.datamodule import StereoDataModule
    from undemon.data.datasets import collate
    from undemon.model import UnDEMoN

    h, w, steps = 32, 128, 150
    overrides = [f"data.root={tiny_dataset}", "model=d_dis", f"data.height={h}", f"data.width={w}"]
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("train", overrides=[*overrides, f"model.optim.total_steps={steps}"])
    data = OmegaConf.to_container(cfg.data, resolve=True)
    dataset = StereoDataModule(data).build_dataset("train")
    batch = collate([dataset[i] for i in range(len(dataset))])
    torch.manual_seed(0)
    model = UnDEMoN(to_dataclass(cfg.model, ModelConfig), height=h, width=w, num_frames=1)
    optim = model.configure_optimizers()["optimizer"]
    for _ in range(steps):
        total, _ = model.compute_losses(batch)
        optim.zero_grad()
        total.backward()
        optim.step()
    with torch.no_grad():
        d0 = model.dispnet(batch["left"])[0]
    l1 = disparity_sensitivity(model.disnet, batch["left"], batch["right"], d0[:, :1], d0[:, 1:])
    for altered in ("shuffled", "halved"):
        dis_cost = l1["dis"][altered] / l1["dis"]["true"] - 1
        bis_cost = l1["bis"][altered] / l1["bis"]["true"] - 1
        assert bis_cost > 0.3, (altered, l1)  # the fit learnt a disparity worth probing
        assert dis_cost >= 0.5 * bis_cost, (altered, l1)


@pytest.mark.parametrize(("key", "value"), [("residual", "bilinear"), ("disp_gain", -1.0)])
def test_a_bad_disnet_setting_is_a_config_error_naming_its_key(key: str, value: object) -> None:
    import dataclasses

    from model_configs import model_config

    from undemon.errors import ConfigError
    from undemon.model import UnDEMoN

    cfg = model_config("d_dis")
    cfg = dataclasses.replace(cfg, disnet=dataclasses.replace(cfg.disnet, **{key: value}))
    with pytest.raises(ConfigError, match=f"model.disnet.{key}"):
        UnDEMoN(cfg, height=32, width=64, num_frames=1)

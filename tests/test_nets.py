"""Tests of undemon.nets against the paper's appendix tables and known answers."""

from __future__ import annotations

import io
import math
from collections.abc import Callable

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from undemon.nets import DISNet, DispNet, PoseNet
from undemon.nets.layers import upsample2x
from undemon.nets.posenet import encoder_output_size

# DispNet table rows (kernel, in, out) with C = output channels of the heads and I = input channels.
# Encoder conv1…conv5b, then upconv5, iconv5, upconv4, iconv4, disp4, upconv3, iconv3, disp3, upconv2,
# iconv2, disp2, upconv1, iconv1, disp1. A transposed conv has as many weights as a conv.
ENCODER_DECODER_TABLE = (
    (7, "I", 32),
    (7, 32, 32),
    (5, 32, 64),
    (5, 64, 64),
    (3, 64, 128),
    (3, 128, 128),
    (3, 128, 256),
    (3, 256, 256),
    (3, 256, 512),
    (3, 512, 512),
    (3, 512, 256),
    (3, 512, 256),
    (3, 256, 128),
    (3, 256, 128),
    (3, 128, "C"),
    (3, 128, 64),
    (3, "128+C", 64),
    (3, 64, "C"),
    (3, 64, 32),
    (3, "64+C", 32),
    (3, 32, "C"),
    (3, 32, 16),
    (3, "16+C", 16),
    (3, 16, "C"),
)
# Hand sum of the table (DispNet: I = 3, C = 2; DISNet: I = 4, C = 3).
DISPNET_PARAMS = 8_003_016
DISNET_PARAMS = 8_007_756
# PoseNet at 256x512 with n = 3: convs 2,177,664 + FC 4096·512+512 + 2·(512·6+6).
POSENET_PARAMS_256x512_N3 = 4_281_484


def table_param_count(in_channels: int, out_channels: int) -> int:
    """Σ k·k·cin·cout + cout over the DispNet table with I, C substituted."""

    def resolve(value: int | str) -> int:
        if isinstance(value, int):
            return value
        symbols = {"I": in_channels, "C": out_channels}
        return sum(int(term) if term.isdigit() else symbols[term] for term in value.split("+"))

    return sum(k * k * resolve(cin) * resolve(cout) + resolve(cout) for k, cin, cout in ENCODER_DECODER_TABLE)


def posenet_param_count(num_frames: int, fc_in: int) -> int:
    """Σ over the PoseNet table: 7 convs, FC 512, heads t and r of (n-1)·3 outputs each."""
    convs = ((7, 3 * num_frames, 16), (5, 16, 32), (3, 32, 64), (3, 64, 128), (3, 128, 256))
    convs += ((3, 256, 256), (3, 256, 512))
    heads = 2 * (512 * (num_frames - 1) * 3 + (num_frames - 1) * 3)
    return sum(k * k * cin * cout + cout for k, cin, cout in convs) + fc_in * 512 + 512 + heads


def param_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def zero_head_weights(net: DispNet | DISNet) -> None:
    """Make each head output its bias only, so activations and biases can be checked exactly."""
    with torch.no_grad():
        for head in net.heads():
            head.weight.zero_()


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


# ----------------------------------------------------------------------------------------- DispNet


def test_dispnet_parameter_count_matches_table() -> None:
    assert table_param_count(3, 2) == DISPNET_PARAMS
    assert param_count(DispNet()) == DISPNET_PARAMS
    # The paper (section 4): DispNet "only uses 8 Million parameters"; counted on the built net.
    assert round(param_count(DispNet()) / 1e6) == 8


def test_dispnet_skip_and_disparity_concatenations() -> None:
    net = DispNet()
    assert [net.iconv5[0].in_channels, net.iconv4[0].in_channels] == [512, 256]
    assert [net.iconv3[0].in_channels, net.iconv2[0].in_channels, net.iconv1[0].in_channels] == [130, 66, 18]


def test_dispnet_outputs_at_256x512_are_in_open_range() -> None:
    net = DispNet()
    with torch.no_grad():
        disps = net(torch.rand(1, 3, 256, 512))
    expected = [(1, 2, 256, 512), (1, 2, 128, 256), (1, 2, 64, 128), (1, 2, 32, 64)]
    assert [tuple(d.shape) for d in disps] == expected
    for disp in disps:
        assert disp.min().item() > 0.0 and disp.max().item() < 0.3


@pytest.mark.parametrize(("batch", "height", "width"), [(3, 64, 128), (1, 96, 320)])
def test_dispnet_any_size_multiple_of_32_and_batch_independence(batch: int, height: int, width: int) -> None:
    net = DispNet().eval()
    images = torch.rand(batch, 3, height, width)
    with torch.no_grad():
        disps = net(images)
        last_alone = net(images[-1:])
    for scale, (disp, alone) in enumerate(zip(disps, last_alone, strict=True)):
        assert tuple(disp.shape) == (batch, 2, height >> scale, width >> scale)
        # A sample's prediction must not depend on the rest of the batch.
        torch.testing.assert_close(disp[-1:], alone, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("net_factory", [DispNet, DISNet])
@pytest.mark.parametrize(("height", "width"), [(65, 128), (64, 100)])
def test_encoder_decoder_rejects_sizes_not_divisible_by_32(
    net_factory: type, height: int, width: int
) -> None:
    net = net_factory()
    with pytest.raises(ValueError, match=f"divisible by 32.*{height}x{width}"):
        net(torch.rand(1, net.in_channels, height, width))


def test_encoder_decoder_rejects_wrong_channel_count() -> None:
    with pytest.raises(ValueError, match=r"B,3,H,W.*\[1, 4, 64, 64\]"):
        DispNet()(torch.rand(1, 4, 64, 64))


def test_dispnet_activation_is_max_disp_sigmoid() -> None:
    net = DispNet(max_disp=0.2)
    zero_head_weights(net)
    with torch.no_grad():
        for head, bias in zip(net.heads(), (-1.0, 0.0, 0.5, 2.0), strict=True):
            head.bias.fill_(bias)
        disps = net(torch.rand(2, 3, 32, 32))
    for disp, bias in zip(disps, (-1.0, 0.0, 0.5, 2.0), strict=True):
        torch.testing.assert_close(disp, torch.full_like(disp, 0.2 / (1.0 + math.exp(-bias))))


def test_init_disp_sets_initial_disparity() -> None:
    torch.manual_seed(0)
    net = DispNet(init_disp=0.03)
    with torch.no_grad():
        finest = net(torch.rand(1, 3, 64, 128))[0]
    # The He-initialised features spread the start around init_disp (issue #22: an output that does not
    # depend on the image is what made seeds collapse), the finest scale's median near it.
    assert abs(finest.median().item() - 0.03) < 0.01
    assert finest.std().item() > 1e-3
    # With the features removed the head outputs its bias alone: exactly init_disp.
    zero_head_weights(net)
    with torch.no_grad():
        for disp in net(torch.rand(1, 3, 32, 32)):
            torch.testing.assert_close(disp, torch.full_like(disp, 0.03))


def test_default_init_starts_at_half_max_disp() -> None:
    net = DispNet()
    zero_head_weights(net)
    with torch.no_grad():
        for disp in net(torch.rand(1, 3, 32, 32)):
            torch.testing.assert_close(disp, torch.full_like(disp, 0.15))


@pytest.mark.parametrize("init_disp", [0.0, 0.3, 0.5])
def test_init_disp_outside_range_raises(init_disp: float) -> None:
    with pytest.raises(ValueError, match="init_disp"):
        DispNet(init_disp=init_disp)


def test_upsample2x_is_bilinear_half_pixel() -> None:
    # align_corners=False: output pixel centres at 0.25, 0.75, … of an input pixel; borders clamp.
    x = torch.tensor([[[[0.0, 1.0]]]])
    expected = torch.tensor([0.0, 0.25, 0.75, 1.0])
    out = upsample2x(x)
    assert out.shape == (1, 1, 2, 4)
    torch.testing.assert_close(out[0, 0, 0], expected)
    torch.testing.assert_close(out[0, 0, 1], expected)


@pytest.mark.parametrize("coarse", [2, 3, 4])
def test_each_coarse_disparity_feeds_the_next_finer_scale(coarse: int) -> None:
    # disp_s enters the network again only as disp_s* in the next finer iconv, so shifting its bias
    # must change disp_{s-1} and leave disp_s+1… (computed before it) exactly as they were.
    net = DispNet().eval()
    x = torch.rand(1, 3, 32, 64)
    with torch.no_grad():
        before = net(x)
        getattr(net, f"pred{coarse}").bias.add_(1.0)
        after = net(x)
    assert not torch.allclose(after[coarse - 2], before[coarse - 2], atol=1e-4, rtol=0)
    for scale in range(coarse, 4):
        assert torch.equal(after[scale], before[scale])


# ------------------------------------------------------------------------------------------ DISNet


def test_disnet_parameter_count_matches_table() -> None:
    net = DISNet()
    assert table_param_count(4, 3) == DISNET_PARAMS
    assert param_count(net) == DISNET_PARAMS
    assert [net.iconv3[0].in_channels, net.iconv2[0].in_channels, net.iconv1[0].in_channels] == [131, 67, 19]


def test_disnet_outputs_three_channels_at_four_scales() -> None:
    with torch.no_grad():
        images = DISNet()(torch.rand(2, 4, 64, 96))
    assert [tuple(i.shape) for i in images] == [(2, 3, 64, 96), (2, 3, 32, 48), (2, 3, 16, 24), (2, 3, 8, 12)]


def test_disnet_has_no_output_activation() -> None:
    net = DISNet()
    zero_head_weights(net)
    with torch.no_grad():
        for head in net.heads():
            head.bias.copy_(torch.tensor([-2.0, 0.5, 7.0]))
        images = net(torch.rand(1, 4, 32, 32))
    for image in images:
        torch.testing.assert_close(image[0, :, 1, 2], torch.tensor([-2.0, 0.5, 7.0]))


# ----------------------------------------------------------------------------------------- PoseNet


@pytest.mark.parametrize(
    ("height", "width", "expected"), [(256, 512, (2, 4)), (64, 128, (1, 1)), (96, 320, (1, 3))]
)
def test_posenet_encoder_output_size_follows_conv_arithmetic(
    height: int, width: int, expected: tuple[int, int]
) -> None:
    assert encoder_output_size(height, width) == expected
    net = PoseNet(2, height, width)
    with torch.no_grad():
        features = net.encoder(torch.rand(1, 6, height, width))
    assert tuple(features.shape) == (1, 512, *expected)
    assert net.fc[0].in_features == expected[0] * expected[1] * 512


@pytest.mark.parametrize("num_frames", [2, 3, 5])
@pytest.mark.parametrize(("height", "width"), [(64, 128), (256, 512)])
def test_posenet_output_shape_and_fc_size(num_frames: int, height: int, width: int) -> None:
    net = PoseNet(num_frames, height, width)
    if height % 128 == 0 and width % 128 == 0:
        assert net.fc[0].in_features == height // 128 * width // 128 * 512
    batch = 3 if height == 64 else 1
    with torch.no_grad():
        poses = net(torch.rand(batch, 3 * num_frames, height, width))
    assert tuple(poses.shape) == (batch, num_frames - 1, 6)


@pytest.mark.parametrize("num_frames", [2, 3, 5])
def test_posenet_parameter_count_at_256x512(num_frames: int) -> None:
    net = PoseNet(num_frames, 256, 512)
    assert param_count(net) == posenet_param_count(num_frames, 2 * 4 * 512)
    if num_frames == 3:
        assert param_count(net) == POSENET_PARAMS_256x512_N3


def test_posenet_output_layout_and_scale() -> None:
    # Zero head weights: the output is pose_scale · bias, reshaped per source as [t | r].
    net = PoseNet(3, 64, 64, pose_scale=0.1)
    with torch.no_grad():
        net.t.weight.zero_()
        net.r.weight.zero_()
        net.t.bias.copy_(torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
        net.r.bias.copy_(torch.tensor([10.0, 20.0, 30.0, 40.0, 50.0, 60.0]))
        poses = net(torch.rand(2, 9, 64, 64))
    expected = 0.1 * torch.tensor([[1.0, 2.0, 3.0, 10.0, 20.0, 30.0], [4.0, 5.0, 6.0, 40.0, 50.0, 60.0]])
    torch.testing.assert_close(poses, expected.expand(2, 2, 6))


def test_posenet_rejects_bad_configuration_and_input() -> None:
    with pytest.raises(ValueError, match="num_frames >= 2"):
        PoseNet(1, 64, 128)
    with pytest.raises(ValueError, match=r"divisible by 32.*64x100"):
        PoseNet(2, 64, 100)
    net = PoseNet(2, 64, 128)
    with pytest.raises(ValueError, match=r"built for 64x128.*128x128"):
        net(torch.rand(1, 6, 128, 128))
    with pytest.raises(ValueError, match="B,6,H,W"):
        net(torch.rand(1, 9, 64, 128))


# --------------------------------------------------------------------------------- all three nets


def _outputs_sum(net: nn.Module, x: Tensor) -> Tensor:
    out = net(x)
    return sum(o.sum() for o in out) if isinstance(out, tuple) else out.sum()


@pytest.mark.parametrize(
    ("make_net", "shape"),
    [(DispNet, (2, 3, 32, 64)), (DISNet, (2, 4, 32, 64)), (lambda: PoseNet(3, 64, 64), (2, 9, 64, 64))],
    ids=["DispNet", "DISNet", "PoseNet"],
)
def test_gradient_reaches_every_parameter(make_net: Callable[[], nn.Module], shape: tuple[int, ...]) -> None:
    net = make_net()
    _outputs_sum(net, torch.rand(*shape)).backward()
    for name, parameter in net.named_parameters():
        assert parameter.grad is not None, name
        assert parameter.grad.abs().sum().item() > 0, name


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_dispnet_trace_and_script_match_eager() -> None:
    net = DispNet().eval()
    x = torch.rand(3, 3, 64, 96)
    with torch.no_grad():
        eager = net(x)
        # Traced at another batch size and size: nothing in the graph may be frozen to them.
        traced = torch.jit.trace(net, torch.rand(1, 3, 32, 64))(x)
        scripted = torch.jit.script(net)(x)
    for expected, from_trace, from_script in zip(eager, traced, scripted, strict=True):
        torch.testing.assert_close(from_trace, expected)
        torch.testing.assert_close(from_script, expected)


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_posenet_scripts() -> None:
    net = PoseNet(3, 64, 64).eval()
    x = torch.rand(2, 9, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(torch.jit.script(net)(x), net(x))


# The TorchScript-based exporter is deprecated (the dynamo one needs onnxscript) and warns twice.
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_dispnet_onnx_export_matches_onnxruntime() -> None:
    ort = pytest.importorskip("onnxruntime")
    net = DispNet().eval()
    buffer = io.BytesIO()
    torch.onnx.export(
        net,
        (torch.rand(1, 3, 64, 128),),
        buffer,
        dynamo=False,
        input_names=["image"],
        output_names=["disp1", "disp2", "disp3", "disp4"],
        dynamic_axes={"image": {0: "batch"}},
    )
    session = ort.InferenceSession(buffer.getvalue(), providers=["CPUExecutionProvider"])
    x = torch.rand(2, 3, 64, 128)
    with torch.no_grad():
        eager = net(x)
    for from_onnx, expected in zip(session.run(None, {"image": x.numpy()}), eager, strict=True):
        np.testing.assert_allclose(from_onnx, expected.numpy(), atol=1e-4, rtol=0)

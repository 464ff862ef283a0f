"""DispNet inference backends (undemon.inference.prepare_dispnet): same outputs as the plain network,
one build per image size, a clear error for what a device or backend cannot run."""

from __future__ import annotations

import importlib.util

import pytest
import torch

import undemon.inference as inference
from undemon.config import EvalRuntimeConfig
from undemon.errors import ConfigError, UndemonError
from undemon.inference import CPU_BACKENDS, predict_disparity, prepare_dispnet, resolve_backend
from undemon.nets import DispNet

CPU = torch.device("cpu")
FAST = ["eager", "jit"] + (["onnxruntime"] if importlib.util.find_spec("onnxruntime") else [])


@pytest.fixture(scope="module")
def net_and_images() -> tuple[DispNet, torch.Tensor, torch.Tensor]:
    torch.manual_seed(0)
    # The synthetic recipe's bound: an untrained He-initialised DispNet under 0.3 spreads its start over a
    # tenth of the width, 3x what trained nets give (their bf16 |Δ| is ~7e-4, inside the tolerance).
    net = DispNet(max_disp=0.1, init_disp=0.03).eval()
    images = torch.rand(3, 3, 64, 128)
    with torch.no_grad():
        reference = net(images)[0]
    return net, images, reference


def _copy(net: DispNet) -> DispNet:
    other = DispNet(max_disp=0.1, init_disp=0.03)
    other.load_state_dict(net.state_dict())
    return other


@pytest.mark.parametrize("backend", FAST)
def test_backends_give_the_plain_networks_disparity(net_and_images, backend: str) -> None:
    net, images, reference = net_and_images
    prepared = prepare_dispnet(_copy(net), CPU, backend)
    (out,) = prepared(images)
    assert out.shape == reference.shape and out.dtype == torch.float32
    torch.testing.assert_close(out, reference, rtol=1e-4, atol=1e-5)
    # The same function as the plain net for the callers: finest left disparity, flip post-processing.
    for post_process in (False, True):
        torch.testing.assert_close(
            predict_disparity(prepared, images, post_process),
            predict_disparity(net, images, post_process),
            rtol=1e-4,
            atol=1e-5,
        )


def test_bf16_is_within_the_tolerance_and_opt_in(net_and_images) -> None:
    net, images, reference = net_and_images
    prepared = prepare_dispnet(_copy(net), CPU, "eager", "bf16-mixed")
    diff = float((prepared(images)[0] - reference).abs().max())
    assert 0 < diff <= inference.INFERENCE_TOLERANCE
    assert EvalRuntimeConfig().precision == "32-true"


def test_a_shape_specialised_backend_pads_the_last_batch_instead_of_building_again(
    net_and_images, monkeypatch: pytest.MonkeyPatch
) -> None:
    net, images, reference = net_and_images
    builds = []
    original = inference._BUILDERS["jit"]
    monkeypatch.setitem(inference._BUILDERS, "jit", lambda m, x: builds.append(x.shape[0]) or original(m, x))
    prepared = prepare_dispnet(_copy(net), CPU, "jit")
    prepared(images)
    (last,) = prepared(images[:2])  # the last batch of a split: padded to the built batch of 3
    torch.testing.assert_close(last, reference[:2], rtol=1e-4, atol=1e-5)
    assert builds == [3]
    prepared(torch.cat((images, images)))  # a larger batch builds for its size
    assert builds == [3, 6]


def test_a_backend_that_changes_the_output_is_refused(
    net_and_images, monkeypatch: pytest.MonkeyPatch
) -> None:
    net = net_and_images[0]
    monkeypatch.setitem(inference._BUILDERS, "jit", lambda module, x: lambda y: module(y) + 2e-3)
    with pytest.raises(
        UndemonError, match=r"jit backend \(32-true\) differs from the plain DispNet by 0\.002"
    ):
        prepare_dispnet(_copy(net), CPU, "jit", size=(64, 128))


def test_backend_choice_and_errors() -> None:
    ort = importlib.util.find_spec("onnxruntime") is not None
    assert CPU_BACKENDS["32-true"] == ("onnxruntime", "eager")
    assert resolve_backend("auto", CPU) == ("onnxruntime" if ort else "eager")
    assert resolve_backend("auto", CPU, precision="bf16-mixed") == "jit"
    assert prepare_dispnet(DispNet(max_disp=0.1), CPU, "auto", "bf16-mixed").backend == "jit"
    assert resolve_backend("auto", torch.device("cuda"), precision="bf16-mixed") == "eager"
    assert resolve_backend("auto", torch.device("cuda")) == "eager"
    with pytest.raises(ConfigError, match=r"'eval\.backend'.*CPU only"):
        resolve_backend("jit", torch.device("cuda"), "eval.backend")
    with pytest.raises(ConfigError, match=r"'backend'.*expected one of auto, eager, jit"):
        prepare_dispnet(DispNet(), CPU, "tensorrt")
    with pytest.raises(ConfigError, match=r"'precision'.*expected one of 32-true, bf16-mixed"):
        prepare_dispnet(DispNet(), CPU, "eager", "fp16")
    with pytest.raises(ConfigError, match=r"'precision'.*32-true precision only"):
        prepare_dispnet(DispNet(), CPU, "onnxruntime", "bf16-mixed")
    for key, value in (("backend", "tensorrt"), ("precision", "16-mixed")):
        with pytest.raises(ConfigError, match=f"'{key}'"):
            EvalRuntimeConfig(**{key: value}).validate()


@pytest.mark.slow
def test_compiled_backend_gives_the_plain_networks_disparity(net_and_images) -> None:
    net, images, reference = net_and_images
    (out,) = prepare_dispnet(_copy(net), CPU, "compile")(images)
    torch.testing.assert_close(out, reference, rtol=1e-4, atol=1e-5)


def test_auto_falls_back_to_eager_without_onnxruntime(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without onnxruntime installed, float32 ``auto`` on a CPU is ``eager`` (it never fails for want of
    the optional package), while naming ``onnxruntime`` says what to install."""
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else real(name, *a)
    )
    assert resolve_backend("auto", CPU) == "eager"
    assert prepare_dispnet(DispNet(max_disp=0.1), CPU, "auto").backend == "eager"
    with pytest.raises(ConfigError, match="pip install onnxruntime"):
        prepare_dispnet(DispNet(), CPU, "onnxruntime")

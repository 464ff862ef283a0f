"""undemon-export: ONNX and TorchScript DispNets that match PyTorch, written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from undemon.cli import export as export_cli
from undemon.errors import ConfigError, UndemonError
from undemon.nets import DispNet

HEIGHT, WIDTH = 64, 128
HPARAMS = {
    "height": HEIGHT,
    "width": WIDTH,
    "num_frames": 1,
    "model": {"name": "d", "nets": ["dispnet"], "max_disp": 0.3, "init_disp": None, "pose_scale": 0.1},
    "camera": {"fx": 0.58, "fy": 1.93, "cx": 0.5, "cy": 0.5, "baseline": 0.54},
}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DispNet]:
    """A ``model=d`` checkpoint in undemon.model's layout, and the DispNet it holds."""
    torch.manual_seed(0)
    net = DispNet(max_disp=0.3).eval()
    path = tmp_path_factory.mktemp("export") / "last.ckpt"
    state_dict = {f"dispnet.{key}": value for key, value in net.state_dict().items()}
    torch.save({"state_dict": state_dict, "hyper_parameters": HPARAMS}, path)
    return path, net


def finest_left(net: DispNet, images: torch.Tensor) -> np.ndarray:
    with torch.no_grad():
        return net(images)[0][:, :1].numpy()


def test_onnx_matches_pytorch_for_batch_1_and_2(
    checkpoint: tuple[Path, DispNet], capsys: pytest.CaptureFixture[str]
) -> None:
    ort = pytest.importorskip("onnxruntime")
    path, net = checkpoint
    assert export_cli.main([f"ckpt_path={path}", "format=onnx"]) == 0
    target = path.with_name("last_dispnet.onnx")
    assert (
        f"wrote {target} (onnx, input B,3,{HEIGHT},{WIDTH}): max abs diff vs PyTorch"
        in capsys.readouterr().out
    )

    session = ort.InferenceSession(str(target), providers=["CPUExecutionProvider"])
    # Dynamic height and width: the export size and two others (another aspect ratio, smaller than it).
    for batch, height, width in ((1, HEIGHT, WIDTH), (2, HEIGHT + 64, WIDTH + 96), (1, 32, 64)):
        images = torch.rand(batch, 3, height, width)
        (disp,) = session.run(None, {"image": images.numpy()})
        assert disp.shape == (batch, 1, height, width)
        np.testing.assert_allclose(disp, finest_left(net, images), atol=1e-4, rtol=0)
    assert sorted(p.name for p in target.parent.iterdir()) == ["last.ckpt", "last_dispnet.onnx"]


def test_onnx_is_verified_at_two_sizes() -> None:
    assert export_cli.verification_sizes(64, 128, dynamic=True) == [(1, 64, 128), (2, 96, 192)]
    assert export_cli.verification_sizes(64, 128, dynamic=False) == [(1, 64, 128), (2, 64, 128)]


@pytest.mark.slow
def test_undemon_export_command_line(checkpoint: tuple[Path, DispNet], tmp_path: Path) -> None:
    """``undemon-export ckpt_path=CKPT format=onnx`` as a user types it (the console script)."""
    import shutil
    import subprocess
    import sys

    ort = pytest.importorskip("onnxruntime")
    path, net = checkpoint
    out = tmp_path / "dispnet.onnx"
    script = shutil.which("undemon-export")
    cmd = [script] if script else [sys.executable, "-m", "undemon.cli.export"]
    done = subprocess.run(
        [*cmd, f"ckpt_path={path}", "format=onnx", f"output={out}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert f"wrote {out} (onnx, input B,3,{HEIGHT},{WIDTH}): max abs diff vs PyTorch" in done.stdout
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    images = torch.rand(1, 3, 96, 224)
    (disp,) = session.run(None, {"image": images.numpy()})
    np.testing.assert_allclose(disp, finest_left(net, images), atol=1e-4, rtol=0)


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_torchscript_matches_pytorch_at_all_scales(checkpoint: tuple[Path, DispNet], tmp_path: Path) -> None:
    path, net = checkpoint
    result = export_cli.export(path, "torchscript", tmp_path / "sub" / "disp.pt", all_scales=True)
    assert result.path == tmp_path / "sub" / "disp.pt"
    assert result.max_abs_diff is not None and result.max_abs_diff <= 1e-4

    loaded = torch.jit.load(str(result.path))
    for batch in (1, 2):
        images = torch.rand(batch, 3, HEIGHT, WIDTH)
        with torch.no_grad():
            scales, expected = loaded(images), net(images)
        assert len(scales) == 4
        for s, (got, want) in enumerate(zip(scales, expected, strict=True)):
            assert got.shape == (batch, 1, HEIGHT >> s, WIDTH >> s)
            torch.testing.assert_close(got, want[:, :1], atol=1e-4, rtol=0)
    assert [p.name for p in result.path.parent.iterdir()] == ["disp.pt"]


def test_failed_verification_leaves_no_file(
    checkpoint: tuple[Path, DispNet], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(export_cli, "TOLERANCE", -1.0)  # any difference, even 0, now fails
    with pytest.raises(UndemonError, match="torchscript export differs from PyTorch"):
        export_cli.export(checkpoint[0], "torchscript", tmp_path / "disp.pt")
    assert list(tmp_path.iterdir()) == []


def test_arguments_are_checked(checkpoint: tuple[Path, DispNet], capsys: pytest.CaptureFixture[str]) -> None:
    assert export_cli.main([f"ckpt_path={checkpoint[0]}", "formt=onnx"]) == 1
    assert "config key 'formt'" in capsys.readouterr().err
    assert export_cli.main([f"ckpt_path={checkpoint[0]}", "height=abc"]) == 1
    assert "config key 'height'" in capsys.readouterr().err
    assert export_cli.main(["format=onnx"]) == 1
    assert "config key 'ckpt_path'" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="format"):
        export_cli.export(checkpoint[0], "tflite")
    with pytest.raises(ConfigError, match="width"):
        export_cli.export(checkpoint[0], "onnx", width=100)

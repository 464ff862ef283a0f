"""``undemon-export``: export a checkpoint's DispNet for inference as ONNX or TorchScript.

Usage (arguments are ``key=value`` pairs like Hydra overrides, checked against :class:`ExportConfig`, so a
mistyped key or a non-integer size is an error naming the key)::

    undemon-export ckpt_path=runs/x/checkpoints/last.ckpt format=onnx
    undemon-export ckpt_path=last.ckpt format=torchscript output=dispnet.pt height=256 width=512

The exported model maps ``B,3,H,W`` images (float in [0, 1], ``H x W`` the export size, by default the
training size) to the finest left disparity ``B,1,H,W`` as a fraction of the width; with
``all_scales=true`` it returns the four scales ``B,1,H/2^s,W/2^s``, finest first. The batch size is free
(a dynamic axis in ONNX; TorchScript traces batch-independent ops). The ONNX model also takes any height
and width that are multiples of 32 (dynamic axes ``height``, ``width``); the TorchScript one is traced at
the export size. Before the file is moved into place, the export is run on random inputs of batch 1 at
the export size and (ONNX) of batch 2 at a second size (``H+32 x W+64``), and compared with PyTorch; the
maximum absolute difference is printed, and an export that differs by more than ``1e-4`` is refused.
ONNX verification uses onnxruntime (``pip install onnxruntime``); without it the ONNX file is written
unverified, with a warning.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torch import Tensor, nn

from undemon.checkpoint import build_dispnet
from undemon.config import ExportConfig, check_network_size, config_error
from undemon.errors import ConfigError, UndemonError
from undemon.io import atomic_path

#: Largest accepted absolute difference between the exported model and PyTorch.
TOLERANCE = 1e-4
FORMATS: tuple[str, ...] = ("onnx", "torchscript")
SUFFIXES: dict[str, str] = {"onnx": ".onnx", "torchscript": ".pt"}


@dataclass(frozen=True)
class ExportResult:
    """Where the model was written, the input size it was exported at, and the verification result
    (``None`` when onnxruntime is missing)."""

    path: Path
    height: int
    width: int
    max_abs_diff: float | None


class DisparityExport(nn.Module):
    """Inference wrapper: ``B,3,H,W`` -> the left disparity ``B,1,H,W`` of the finest scale, or with
    ``all_scales`` a tuple of the four ``B,1,H/2^s,W/2^s`` left disparities (the right disparity and the
    training-only outputs are dropped)."""

    def __init__(self, dispnet: nn.Module, all_scales: bool = False) -> None:
        super().__init__()
        self.dispnet = dispnet
        self.all_scales = all_scales

    def forward(self, images: Tensor) -> Tensor | tuple[Tensor, ...]:
        scales = self.dispnet(images)
        if self.all_scales:
            return tuple(disp[:, :1] for disp in scales)
        return scales[0][:, :1]


def _as_tuple(outputs: Any) -> tuple[Tensor, ...]:
    return tuple(outputs) if isinstance(outputs, (tuple, list)) else (outputs,)


def _max_abs_diff(reference: Sequence[Tensor], exported: Sequence[Any]) -> float:
    """Largest ``|a - b|`` over all outputs; a shape mismatch is an error, not a small number."""
    worst = 0.0
    for ref, out in zip(reference, exported, strict=True):
        out = torch.as_tensor(out)
        if out.shape != ref.shape:
            raise UndemonError(f"exported model returned shape {list(out.shape)}, PyTorch {list(ref.shape)}")
        worst = max(worst, (out.float() - ref.float()).abs().max().item())
    return worst


def verification_sizes(height: int, width: int, dynamic: bool) -> list[tuple[int, int, int]]:
    """``(batch, H, W)`` of the check inputs: batch 1 at the export size, batch 2 at the same size or, for a
    model with dynamic height and width, at ``H+32 x W+64`` (another size, another aspect ratio)."""
    second = (height + 32, width + 64) if dynamic else (height, width)
    return [(1, height, width), (2, *second)]


def _verification_inputs(height: int, width: int, dynamic: bool = False) -> list[Tensor]:
    """Random images of :func:`verification_sizes` (batch 2 checks that the batch axis really is free)."""
    generator = torch.Generator().manual_seed(0)
    return [
        torch.rand(b, 3, h, w, generator=generator) for b, h, w in verification_sizes(height, width, dynamic)
    ]


def export_onnx(module: DisparityExport, path: Path, height: int, width: int, opset: int) -> float | None:
    """Write ``module`` as ONNX with dynamic batch, height and width axes; return the max abs diff vs
    PyTorch over :func:`verification_sizes` (``None`` without onnxruntime)."""
    names = [f"disp{s}" for s in range(1, 5)] if module.all_scales else ["disp"]
    # The TorchScript-based exporter (dynamo=False) handles this plain conv net directly; the dynamo
    # exporter would additionally need onnxscript, which the project does not depend on. Its deprecation
    # warning is not actionable for the user, so it is silenced.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            module,
            (torch.rand(1, 3, height, width),),
            str(path),
            input_names=["image"],
            output_names=names,
            dynamic_axes={
                "image": {0: "batch", 2: "height", 3: "width"},
                **{name: {0: "batch", 2: f"{name}_height", 3: f"{name}_width"} for name in names},
            },
            opset_version=opset,
            dynamo=False,
        )
    if importlib.util.find_spec("onnxruntime") is None:
        print("warning: onnxruntime is not installed, the ONNX export is not verified", file=sys.stderr)
        return None
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    worst = 0.0
    for images in _verification_inputs(height, width, dynamic=True):
        with torch.inference_mode():
            reference = _as_tuple(module(images))
        worst = max(worst, _max_abs_diff(reference, session.run(None, {"image": images.numpy()})))
    return worst


def export_torchscript(module: DisparityExport, path: Path, height: int, width: int) -> float:
    """Write ``module`` as a traced TorchScript file; return the max abs diff vs PyTorch after reloading.

    Tracing (not scripting) because the shape check in the networks is Python control flow that is
    skipped while tracing; the traced graph holds only the tensor ops. ``torch.jit`` warns that it is
    deprecated on every call; the user asked for this format, so the warning is silenced.
    """
    with warnings.catch_warnings(), torch.inference_mode():
        warnings.simplefilter("ignore", DeprecationWarning)
        traced = torch.jit.trace(module, torch.rand(1, 3, height, width))
        torch.jit.save(traced, str(path))
        loaded = torch.jit.load(str(path), map_location="cpu")
        worst = 0.0
        for images in _verification_inputs(height, width):
            worst = max(worst, _max_abs_diff(_as_tuple(module(images)), _as_tuple(loaded(images))))
    return worst


def export(
    ckpt_path: str | Path,
    format: str = "onnx",
    output: str | Path | None = None,
    height: int | None = None,
    width: int | None = None,
    all_scales: bool = False,
    opset: int = 17,
) -> ExportResult:
    """Export the checkpoint's DispNet (see the module docstring) and verify it.

    The file is written under a temporary name in the output folder and renamed into place only after
    verification, so a failed or interrupted export never leaves a file at ``output``.

    Raises:
        ConfigError: unknown format, size not a multiple of 32, opset below 17.
        DataError: unreadable checkpoint.
        UndemonError: the export differs from PyTorch by more than :data:`TOLERANCE`.
    """
    if format not in FORMATS:
        raise ConfigError("format", f"expected one of {', '.join(FORMATS)}, got {format!r}")
    if opset < 17:
        raise ConfigError("opset", f"must be at least 17, got {opset}")
    net, hparams = build_dispnet(ckpt_path)
    height = check_network_size("height", int(hparams["height"]) if height is None else height)
    width = check_network_size("width", int(hparams["width"]) if width is None else width)
    module = DisparityExport(net, all_scales).eval()
    ckpt_path = Path(ckpt_path)
    target = (
        Path(output)
        if output is not None
        else ckpt_path.with_name(f"{ckpt_path.stem}_dispnet{SUFFIXES[format]}")
    )
    # The exporters write a temporary name beside the target that replaces it only once checked.
    with atomic_path(target) as tmp:
        if format == "onnx":
            diff = export_onnx(module, tmp, height, width, opset)
        else:
            diff = export_torchscript(module, tmp, height, width)
        if diff is not None and diff > TOLERANCE:
            raise UndemonError(
                f"{format} export differs from PyTorch by {diff:.3g} > {TOLERANCE:g}; not written"
            )
    return ExportResult(path=target, height=height, width=width, max_abs_diff=diff)


def parse_args(argv: Sequence[str]) -> ExportConfig:
    """``key=value`` arguments -> a validated :class:`ExportConfig` (ConfigError names a bad key)."""
    for arg in argv:
        if "=" not in arg:
            raise ConfigError(arg, "arguments are key=value pairs, e.g. ckpt_path=last.ckpt format=onnx")
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(ExportConfig), OmegaConf.from_dotlist(list(argv)))
        return OmegaConf.to_object(cfg)  # type: ignore[return-value]
    except OmegaConfBaseException as err:
        raise config_error(err) from None


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; prints one line per error instead of a traceback and returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    if any(arg in ("-h", "--help") for arg in argv):
        print(__doc__)
        return 0
    try:
        cfg = parse_args(argv)
        result = export(
            cfg.ckpt_path, cfg.format, cfg.output, cfg.height, cfg.width, cfg.all_scales, cfg.opset
        )
    except UndemonError as err:
        print(f"undemon-export: {err}", file=sys.stderr)
        return 1
    check = (
        "not verified"
        if result.max_abs_diff is None
        else f"max abs diff vs PyTorch {result.max_abs_diff:.3g}"
    )
    print(f"wrote {result.path} ({cfg.format}, input B,3,{result.height},{result.width}): {check}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

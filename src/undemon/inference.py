"""Running a trained DispNet: disparity prediction (with monodepth's flip post-processing), the device,
the inference backend, and disparity -> metric depth. One implementation for validation during training,
``eval.py`` and ``predict.py``, so the three give the same numbers for the same checkpoint.

Backends (:func:`prepare_dispnet`; ``backend=`` of ``eval.py`` and ``predict.py``) run the same weights with
less overhead; every one is checked against the plain network when it is built and refused if its
finest disparity on the batch it is built on differs by more than :data:`INFERENCE_TOLERANCE`:

* ``eager``: the module as it is, with NHWC (``channels_last``) activations on the CPU, where oneDNN's
  convolutions are faster in that layout;
* ``jit``: traced, frozen and ``torch.jit.optimize_for_inference``-d: oneDNN convolutions with their
  weights reordered once and ReLU fused (CPU; one trace per input shape);
* ``compile``: ``torch.compile`` with inductor's ``freezing`` (weights constant-folded and prepacked;
  compiled once per input shape, on the first call);
* ``onnxruntime``: exported to ONNX in memory and run by ONNX Runtime's CPU provider (CPU, ``32-true``).

``auto`` is :data:`CPU_BACKENDS` of the precision on a CPU and ``eager`` on CUDA.
``precision="bf16-mixed"`` runs the convolutions in bfloat16 (autocast), for CPUs with bf16 matrix units
and for GPUs; its outputs differ from float32 by ~1e-3 of the width, so it is opt-in.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import warnings
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from undemon.config import DEVICES, INFERENCE_BACKENDS, INFERENCE_PRECISIONS
from undemon.errors import ConfigError, UndemonError
from undemon.geometry import disp_to_depth

#: The ``auto`` backend on a CPU per precision: the fastest one end to end (benchmarks/README.md). In
#: float32 ``onnxruntime`` where it is installed (``pip install -e ".[onnx]"``; built in about a second),
#: else ``eager`` (``compile`` runs a batch faster, but its build costs more than it saves over an Eigen
#: split; ``jit`` is slower); in bfloat16 ``jit`` (its fused, pre-reordered oneDNN convolutions beat
#: eager autocast, which casts the weights on every call; built in under a second).
CPU_BACKENDS: dict[str, tuple[str, ...]] = {"32-true": ("onnxruntime", "eager"), "bf16-mixed": ("jit",)}
#: Largest accepted ``|Δ|`` of a prepared DispNet's finest disparity (fraction of the width) against the
#: plain network, checked when it is built.
INFERENCE_TOLERANCE = 1e-3
#: A DispNet or a prepared one: ``B,3,h,w`` images -> a sequence whose first entry is ``B,2,h,w``.
DisparityNet = Callable[[Tensor], Sequence[Tensor]]


def resolve_device(device: str, key: str = "device") -> torch.device:
    """``auto`` -> CUDA when available, else the CPU; ``cuda`` without a GPU is a ConfigError naming
    ``key``."""
    if device not in DEVICES:
        raise ConfigError(key, f"expected one of {', '.join(DEVICES)}, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError(key, "cuda was requested but no CUDA device is available")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def predict_disparity(
    dispnet: DisparityNet, images: Tensor, post_process: bool = False, disp: Tensor | None = None
) -> Tensor:
    """Left disparity of the finest scale, ``B,3,h,w`` images -> ``B,h,w`` (fraction of the width).

    With ``post_process``, monodepth's flip averaging (:func:`post_process_disparity`) with a second pass
    on the mirrored images. ``disp`` is the plain prediction when the caller already has it (validation
    needs the full output for its reconstructions). ``dispnet`` is a DispNet or a network prepared by
    :func:`prepare_dispnet`. No gradient mode is set here: callers decide.
    """
    if disp is None:
        disp = dispnet(images)[0][:, 0]
    if not post_process:
        return disp
    # The mirrored images' *left* disparity, flipped back inside post_process_disparity.
    return post_process_disparity(disp, dispnet(images.flip(-1))[0][:, 0])


def resize_disparity(disp: Tensor, gt_shape: tuple[int, int]) -> Tensor:
    """Bilinear resize of a disparity map ``[h, w]`` to ``gt_shape = (H, W)``, values unchanged.

    ``align_corners=False`` is what cv2's ``INTER_LINEAR`` (used by the reference) computes: pixel centres
    at half-integers. No antialiasing, like cv2.
    """
    return F.interpolate(disp[None, None], size=gt_shape, mode="bilinear", align_corners=False)[0, 0]


def disparity_to_depth_at_gt(
    disp: Tensor, gt_shape: tuple[int, int], focal: float | Tensor, baseline: float | Tensor
) -> Tensor:
    """Depth ``[H, W]`` in metres at GT resolution from a disparity predicted at model resolution.

    Args:
        disp: ``[h, w]`` left disparity as a fraction of the image width (model resolution).
        gt_shape: ``(H, W)`` of the ground truth.
        focal: focal length in pixels at GT resolution (``P_rect_02[0, 0]``).
        baseline: stereo baseline in metres.

    The *disparity* is resized (not the depth), then turned into GT pixels by the GT width
    (docs/evaluation_protocol.md §1.4); a zero disparity gives depth 0 (``zero_disparity="no_depth"``).
    """
    return disp_to_depth(
        resize_disparity(disp, gt_shape), focal, baseline, gt_shape[1], zero_disparity="no_depth"
    )


def post_process_disparity(disp: Tensor, disp_of_flipped_input: Tensor) -> Tensor:
    """MD1 flip post-processing (docs/evaluation_protocol.md §1.8) at model resolution.

    Args:
        disp: ``[B, H, W]`` left disparity predicted on the input images.
        disp_of_flipped_input: ``[B, H, W]`` left disparity predicted on the horizontally flipped input
            images, **as the network returned it** (not flipped back: this function flips it back).

    Returns:
        ``[B, H, W]``: the flipped-back prediction in the left 5 % of columns, the original in the right
        5 %, the plain average in the middle, with 5 %-wide linear blends between them. The image borders
        are where one of the two predictions has no stereo evidence (the occluded strip), so each side
        takes the prediction whose view saw it.
    """
    if disp.shape != disp_of_flipped_input.shape or disp.dim() != 3:
        raise ValueError(
            f"expected two [B, H, W] tensors, got {tuple(disp.shape)}"
            f" and {tuple(disp_of_flipped_input.shape)}"
        )
    flipped_back = disp_of_flipped_input.flip(-1)
    mean = 0.5 * (disp + flipped_back)
    x = torch.linspace(0.0, 1.0, disp.shape[-1], dtype=torch.float64, device=disp.device)
    left_ramp = (1.0 - (20.0 * (x - 0.05)).clamp(0.0, 1.0)).to(disp.dtype)
    right_ramp = left_ramp.flip(0)
    return right_ramp * disp + left_ramp * flipped_back + (1.0 - left_ramp - right_ramp) * mean


# --------------------------------------------------------------------------------------------------
# Backends
# --------------------------------------------------------------------------------------------------


class _Finest(nn.Module):
    """DispNet -> its finest ``B,2,H,W`` output in float32, inputs in ``memory_format`` (what every
    backend runs: the coarser scales are computed anyway, only the finest leaves the network)."""

    def __init__(self, dispnet: nn.Module, memory_format: torch.memory_format, bf16: bool) -> None:
        super().__init__()
        self.dispnet = dispnet
        self.memory_format = memory_format
        self.bf16 = bf16

    def forward(self, images: Tensor) -> Tensor:
        images = images.contiguous(memory_format=self.memory_format)
        autocast = (
            torch.autocast(images.device.type, dtype=torch.bfloat16)
            if self.bf16
            else contextlib.nullcontext()
        )
        with autocast:
            disp = self.dispnet(images)[0]
        return disp.float().contiguous()


class PreparedDispNet:
    """A DispNet behind one of :data:`~undemon.config.INFERENCE_BACKENDS`: ``B,3,h,w`` images ->
    ``(B,2,h,w,)`` (the finest scale only), float32 on the images' device.

    Backends that specialise on the input shape (``jit``, ``compile``) build one runner per image size on
    first use; a smaller batch than the one built (the last batch of a split) is padded up to it with
    copies of its last image rather than built again, a larger one builds anew.
    """

    def __init__(
        self, backend: str, precision: str, build: Callable[[Tensor], Callable[[Tensor], Tensor]], pads: bool
    ) -> None:
        self.backend = backend
        self.precision = precision
        self._build = build
        self._pads = pads
        self._runners: dict[tuple[int, ...], tuple[int, Callable[[Tensor], Tensor]]] = {}

    def __call__(self, images: Tensor) -> tuple[Tensor]:
        batch, key = images.shape[0], tuple(images.shape[1:])
        entry = self._runners.get(key)
        if entry is None or (self._pads and entry[0] < batch):
            entry = self._runners[key] = (batch, self._build(images))
        built, runner = entry
        with torch.inference_mode():
            if self._pads and batch < built:
                padded = torch.cat((images, images[-1:].expand(built - batch, *key)))
                return (runner(padded)[:batch],)
            return (runner(images),)

    def __repr__(self) -> str:
        return f"PreparedDispNet(backend={self.backend!r}, precision={self.precision!r})"


def resolve_backend(
    backend: str, device: torch.device, key: str = "backend", precision: str = "32-true"
) -> str:
    """``auto`` -> the first available backend of the precision's :data:`CPU_BACKENDS` on a CPU, ``eager``
    elsewhere; a CPU-only backend on another device is a ConfigError naming ``key``."""
    if backend not in INFERENCE_BACKENDS:
        raise ConfigError(key, f"expected one of {', '.join(INFERENCE_BACKENDS)}, got {backend!r}")
    if backend == "auto":
        if device.type != "cpu":
            return "eager"
        candidates = CPU_BACKENDS.get(precision, ("eager",))
        return next((name for name in candidates if _installed(name)), "eager")
    if backend in ("jit", "onnxruntime") and device.type != "cpu":
        raise ConfigError(key, f"the {backend} backend runs on the CPU only, got device {device}")
    return backend


def _installed(backend: str) -> bool:
    """Whether the package a backend runs on is importable (only ``onnxruntime`` is optional)."""
    return backend != "onnxruntime" or importlib.util.find_spec("onnxruntime") is not None


def prepare_dispnet(
    dispnet: nn.Module,
    device: torch.device,
    backend: str = "auto",
    precision: str = "32-true",
    size: tuple[int, int] | None = None,
) -> PreparedDispNet:
    """``dispnet`` on ``device`` behind an inference backend (module docstring), in eval mode.

    Args:
        dispnet: a DispNet (moved to ``device`` and, on a CPU, to ``channels_last``; its state dict is
            unchanged).
        device: where it runs.
        backend: one of :data:`INFERENCE_BACKENDS`.
        precision: one of :data:`INFERENCE_PRECISIONS`.
        size: ``(h, w)`` of the inputs, to build and check the backend now (batch 1, random images);
            without it the backend is built and checked on its first input.

    Raises:
        ConfigError: unknown backend or precision, or a combination the device or backend cannot run.
        UndemonError: the prepared network's finest disparity differs from the plain network's by more
            than :data:`INFERENCE_TOLERANCE` (it is not used).
    """
    if precision not in INFERENCE_PRECISIONS:
        raise ConfigError(
            "precision", f"expected one of {', '.join(INFERENCE_PRECISIONS)}, got {precision!r}"
        )
    name = resolve_backend(backend, device, precision=precision)
    bf16 = precision == "bf16-mixed"
    if bf16 and name == "onnxruntime":
        raise ConfigError("precision", "the onnxruntime backend runs in 32-true precision only")
    if not _installed(name):
        raise ConfigError("backend", "the onnxruntime backend needs: pip install onnxruntime")
    memory_format = torch.channels_last if device.type == "cpu" else torch.contiguous_format
    dispnet = dispnet.to(device).eval()
    if device.type == "cpu":
        dispnet = dispnet.to(memory_format=torch.channels_last)
    module = _Finest(dispnet, memory_format, bf16).eval()

    def build(images: Tensor) -> Callable[[Tensor], Tensor]:
        runner = _BUILDERS[name](module, images)
        if name != "eager" or bf16:  # float32 eager is the plain network itself (only its layout differs)
            _check(dispnet, runner, images, name, precision)
        return runner

    prepared = PreparedDispNet(name, precision, build, pads=name in ("jit", "compile"))
    if size is not None:
        prepared(torch.rand(1, 3, *size, device=device, generator=None))
    return prepared


def _check(
    dispnet: nn.Module, runner: Callable[[Tensor], Tensor], images: Tensor, name: str, precision: str
) -> None:
    """Refuse a backend whose output on ``images`` (the batch it was built on: real data, not noise)
    differs from the plain network's by more than the tolerance."""
    with torch.inference_mode():
        reference = dispnet(images.contiguous())[0].float()
        diff = float((runner(images) - reference).abs().max())
    if not diff <= INFERENCE_TOLERANCE:
        raise UndemonError(
            f"the {name} backend ({precision}) differs from the plain DispNet by {diff:.3g} "
            f"> {INFERENCE_TOLERANCE:g} (fraction of the width); use another backend or precision"
        )


def _eager(module: _Finest, images: Tensor) -> Callable[[Tensor], Tensor]:
    return module


def _jit(module: _Finest, images: Tensor) -> Callable[[Tensor], Tensor]:
    # torch.jit warns that it is deprecated on every call; the graph passes used here still work.
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(module, images, check_trace=False)
        return torch.jit.optimize_for_inference(torch.jit.freeze(traced.eval()))


def _compile(module: _Finest, images: Tensor) -> Callable[[Tensor], Tensor]:
    # freezing: weights become constants that inductor folds and prepacks for oneDNN; one graph per
    # input shape (dynamic=False), compiled on the first call.
    return torch.compile(module, dynamic=False, options={"freezing": True})


def _onnxruntime(module: _Finest, images: Tensor) -> Callable[[Tensor], Tensor]:
    import onnxruntime

    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            (images,),
            buffer,
            input_names=["image"],
            output_names=["disp"],
            dynamic_axes={"image": {0: "batch"}, "disp": {0: "batch"}},
            opset_version=17,
            dynamo=False,
        )
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    session = onnxruntime.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])

    def run(batch: Tensor) -> Tensor:
        out = session.run(None, {"image": batch.detach().cpu().contiguous().numpy()})[0]
        return torch.from_numpy(out)

    return run


_BUILDERS: dict[str, Callable[[_Finest, Tensor], Callable[[Tensor], Tensor]]] = {
    "eager": _eager,
    "jit": _jit,
    "compile": _compile,
    "onnxruntime": _onnxruntime,
}

"""Load trained networks from a Lightning checkpoint without trusting the file.

A checkpoint may come from anyone (a colleague, a download), and ``torch.load`` with full unpickling
runs arbitrary code. Everything here therefore loads with ``weights_only=True``: only tensors and plain
containers (dict, list, tuple, str, numbers, ``OrderedDict``, ``Counter``) are accepted, and a file that
holds any other Python object is refused with a :class:`~undemon.errors.DataError` naming it.

Checkpoint contract (written by :class:`undemon.model.UnDEMoN` through Lightning):

* ``state_dict``: tensors keyed ``dispnet.*``, ``disnet.*`` and ``posenet.*``; only the networks that the
  ablation built are present (a ``model=d`` checkpoint has only ``dispnet.*``).
* ``hyper_parameters``: plain containers with at least ``height``, ``width``, ``num_frames``, ``model``
  (the :class:`~undemon.config.ModelConfig` as a dict; here only ``max_disp`` and ``pose_scale`` matter,
  the sigmoid range of DispNet and the output scale of PoseNet, which are not parameters), and
  ``camera = {fx, fy, cx, cy, baseline}`` of the training data, the intrinsics normalised by the image
  width (``fx``, ``cx``) and height (``fy``, ``cy``), the baseline in metres; and ``data``, the training
  :class:`~undemon.config.DataConfig` as a dict (``eval.py`` without ``data=`` evaluates its test split;
  a checkpoint without it must be given ``data=``).
"""

from __future__ import annotations

import pickle
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from undemon.errors import DataError
from undemon.nets import DispNet, PoseNet

#: ``hyper_parameters`` keys every checkpoint must carry, and the keys of its ``camera`` entry.
REQUIRED_HPARAMS: tuple[str, ...] = ("height", "width", "num_frames", "model", "camera")
REQUIRED_CAMERA: tuple[str, ...] = ("fx", "fy", "cx", "cy", "baseline")


def load_checkpoint(path: str | Path) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """Read a checkpoint safely and return ``(state_dict, hyper_parameters)``.

    Raises:
        DataError: the file is missing, not a PyTorch checkpoint, truncated, holds Python objects other
            than tensors and plain containers, or lacks ``state_dict`` / a required hyperparameter.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "checkpoint not found" if not path.exists() else "checkpoint is not a file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        # The weights-only unpickler explains itself over many lines; keep the one that says what it met.
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(err))
        if found:
            raise DataError(
                path,
                f"refused to load: the checkpoint holds a {found.group(1)} object, and only tensors and "
                "plain containers are loaded (weights_only=True) because unpickling anything else can run "
                "code from the file",
            ) from None
        reason = re.search(r"WeightsUnpickler error:\s*(.+)", str(err))
        detail = reason.group(1).strip() if reason else str(err).splitlines()[0]
        raise DataError(path, f"not a readable PyTorch checkpoint ({detail})") from None
    except Exception as err:
        # Bytes that are neither a zip archive nor a pickle reach the legacy-format reader, which fails
        # with whatever error the garbage provokes (KeyError, EOFError, RuntimeError, ...).
        raise DataError(path, f"not a readable PyTorch checkpoint ({type(err).__name__}: {err})") from None

    if not isinstance(checkpoint, Mapping):
        raise DataError(path, f"expected a checkpoint dict, got {type(checkpoint).__name__}")
    state_dict = checkpoint.get("state_dict")
    if not isinstance(state_dict, Mapping) or not state_dict:
        raise DataError(path, "no 'state_dict' (expected a Lightning checkpoint of undemon.model.UnDEMoN)")
    hparams = checkpoint.get("hyper_parameters")
    if not isinstance(hparams, Mapping):
        raise DataError(
            path, "no 'hyper_parameters' (expected a Lightning checkpoint of undemon.model.UnDEMoN)"
        )
    missing = [key for key in REQUIRED_HPARAMS if key not in hparams]
    if missing:
        raise DataError(path, f"hyper_parameters lack {', '.join(map(repr, missing))}")
    camera = hparams["camera"]
    if not isinstance(camera, Mapping) or any(key not in camera for key in REQUIRED_CAMERA):
        raise DataError(path, f"hyper_parameters['camera'] must have the keys {', '.join(REQUIRED_CAMERA)}")
    if not isinstance(hparams["model"], Mapping) or "max_disp" not in hparams["model"]:
        raise DataError(path, "hyper_parameters['model'] must be a dict with 'max_disp'")
    return dict(state_dict), dict(hparams)


def _subnet_state(state_dict: Mapping[str, Tensor], prefix: str) -> dict[str, Tensor]:
    """One network's entries with ``prefix.`` stripped: ``dispnet.conv1.0.weight -> conv1.0.weight``."""
    start = f"{prefix}."
    return {key[len(start) :]: value for key, value in state_dict.items() if key.startswith(start)}


def _load_into(net: nn.Module, weights: Mapping[str, Tensor], path: Path, prefix: str) -> None:
    """Strictly load ``weights``; a mismatch means the checkpoint is for another architecture."""
    try:
        net.load_state_dict(weights, strict=True)
    except RuntimeError:
        # torch's message spans a line per key; say what differs in one line.
        expected = net.state_dict()
        missing = [k for k in expected if k not in weights]
        unexpected = [k for k in weights if k not in expected]
        reshaped = [k for k in expected if k in weights and weights[k].shape != expected[k].shape]
        parts = [
            f"{len(keys)} {what} (e.g. {prefix}.{keys[0]})"
            for keys, what in (
                (missing, "missing"),
                (unexpected, "unexpected"),
                (reshaped, "of another shape"),
            )
            if keys
        ]
        raise DataError(
            path, f"'{prefix}.*' weights do not fit {type(net).__name__}: {', '.join(parts)}"
        ) from None


def _dispnet(state_dict: Mapping[str, Tensor], hparams: Mapping[str, Any], path: Path) -> DispNet:
    weights = _subnet_state(state_dict, "dispnet")
    if not weights:
        raise DataError(path, "no 'dispnet.*' weights in state_dict")
    # init_disp is left out: it only initialises the output biases, which the weights overwrite.
    try:
        net = DispNet(max_disp=float(hparams["model"]["max_disp"]))
    except (TypeError, ValueError) as err:
        raise DataError(path, f"hyper_parameters['model']['max_disp']: {err}") from None
    _load_into(net, weights, path, "dispnet")
    return net.eval()


def _posenet(state_dict: Mapping[str, Tensor], hparams: Mapping[str, Any], path: Path) -> PoseNet | None:
    """The PoseNet, or None when the checkpoint has no ``posenet.*`` weights."""
    weights = _subnet_state(state_dict, "posenet")
    if not weights:
        return None
    # pose_scale multiplies the outputs but is not a parameter, so it must come from the run's config.
    if "pose_scale" not in hparams["model"]:
        raise DataError(path, "hyper_parameters['model'] lacks 'pose_scale' (PoseNet's output scale)")
    try:
        net = PoseNet(
            num_frames=int(hparams["num_frames"]),
            height=int(hparams["height"]),
            width=int(hparams["width"]),
            pose_scale=float(hparams["model"]["pose_scale"]),
        )
    except (TypeError, ValueError) as err:
        raise DataError(path, f"hyper_parameters do not build a PoseNet: {err}") from None
    _load_into(net, weights, path, "posenet")
    return net.eval()


def load_net_weights(
    nets: Mapping[str, nn.Module], state_dict: Mapping[str, Tensor], path: str | Path
) -> tuple[list[str], dict[str, str]]:
    """Fine-tuning: copy ``state_dict``'s ``<net>.*`` weights (from :func:`load_checkpoint`) into each net
    of ``nets`` whose parameters they fit exactly (names and shapes); the others keep their fresh
    initialisation. A net is loaded whole or not at all.

    Returns:
        ``(loaded net names, {fresh net name: why}``), e.g. ``{"posenet": "not in the checkpoint"}``.
    """
    loaded: list[str] = []
    fresh: dict[str, str] = {}
    for name, net in nets.items():
        weights = _subnet_state(state_dict, name)
        if not weights:
            fresh[name] = "not in the checkpoint"
            continue
        own = net.state_dict()
        if set(weights) != set(own):
            fresh[name] = f"the checkpoint's {name} has other layers"
            continue
        differ = [k for k, v in own.items() if v.shape != weights[k].shape]
        if differ:
            shapes = f"{tuple(weights[differ[0]].shape)} vs {tuple(own[differ[0]].shape)}"
            fresh[name] = f"{len(differ)} tensors of other shapes, e.g. {differ[0]} {shapes}"
            continue
        _load_into(net, weights, Path(path), name)
        loaded.append(name)
    return loaded, fresh


_NO_POSENET = "no 'posenet.*' weights: the run had no PoseNet (model=d or model=d_dis)"


def build_dispnet(path: str | Path) -> tuple[DispNet, dict[str, Any]]:
    """The checkpoint's DispNet in eval mode on the CPU, and the checkpoint's hyperparameters.

    Works for every ablation (``d``, ``d_dis``, ``d_dis_p``): only the ``dispnet.*`` weights are read.
    ``max_disp`` is not a parameter (it scales the sigmoid), so it comes from ``hyper_parameters['model']``.

    Raises:
        DataError: see :func:`load_checkpoint`, or no / mismatching ``dispnet.*`` weights.
    """
    path = Path(path)
    state_dict, hparams = load_checkpoint(path)
    return _dispnet(state_dict, hparams, path), hparams


def build_posenet(path: str | Path) -> tuple[PoseNet, dict[str, Any]]:
    """The checkpoint's PoseNet in eval mode on the CPU, and the checkpoint's hyperparameters.

    Raises:
        DataError: see :func:`load_checkpoint`; also when the run had no PoseNet (``model=d``/``d_dis``).
    """
    path = Path(path)
    state_dict, hparams = load_checkpoint(path)
    net = _posenet(state_dict, hparams, path)
    if net is None:
        raise DataError(path, _NO_POSENET)
    return net, hparams


def build_nets(
    path: str | Path, need_posenet: bool = False
) -> tuple[DispNet, PoseNet | None, dict[str, Any]]:
    """``(DispNet, PoseNet or None, hyper_parameters)`` from one read of the checkpoint, nets in eval mode
    on the CPU. PoseNet is None for a run without one (``model=d``/``d_dis``).

    Raises:
        DataError: see :func:`build_dispnet` and :func:`build_posenet` (the latter only with
            ``need_posenet``).
    """
    path = Path(path)
    state_dict, hparams = load_checkpoint(path)
    dispnet = _dispnet(state_dict, hparams, path)
    posenet = _posenet(state_dict, hparams, path)
    if need_posenet and posenet is None:
        raise DataError(path, _NO_POSENET)
    return dispnet, posenet, hparams

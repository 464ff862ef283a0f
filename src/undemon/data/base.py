"""The data contract: what :class:`~undemon.data.datamodule.StereoDataModule` needs of a dataset.

A data option (``conf/data/<name>.yaml``) names its dataset class by ``data.dataset._target_``; the
node's other keys are that class's own constructor arguments (its *options*, e.g. the KITTI raw
dataset's ``gt_source``). Any importable subclass of :class:`StereoDataset` works, in ``src/`` or in a
researcher's own package. The DataModule builds one dataset per stage (``train``/``val``/``test``) as::

    cls(root=..., split_file=..., height=..., width=..., num_frames=..., with_gt=..., **options)

``root`` is ``data.root`` (its sub-folder :attr:`StereoDataset.synthetic_tree` with ``data.synthetic``),
``split_file`` the stage's resolved split list (``None`` only for a training set of a dataset that
needs none, :attr:`StereoDataset.needs_split`), ``height``/``width`` the network size, ``num_frames``
the snippet length, ``with_gt`` whether val/test samples add the ground truth the model scores.

A sample is a dict of tensors at network size ``(H, W)`` (``docs/design.md``): ``left``, ``right``
(``3,H,W`` float in [0, 1]); with ``num_frames > 1`` ``sources``, ``sources_right`` (``S,3,H,W``, the
temporal neighbours) and optionally ``source_valid`` (``S`` bool); ``K`` (``3,3`` intrinsics of ``left``
at ``(H, W)``), ``baseline`` (``()`` m), ``index`` (``()`` int64), ``native_size`` (``(2,)`` int64),
``native_focal`` (``()`` px); with ``with_gt`` the keys of :attr:`StereoDataset.ground_truth_kinds`:
``gt_depth`` + ``gt_focal`` (depth), ``gt_disp`` (disparity), ``gt_poses`` (poses).

What the generic code reads of the class (no list of dataset names anywhere): the validation metric
that ranks checkpoints and the "train set mean" baseline follow :attr:`StereoDataset.ground_truth_kinds`,
snippet lengths and the test loader's snippets too (pose ground truth is scored on snippets).

The ``K`` of a sample follows the pixel-centre rule for an image file resized to the network size
(:func:`resize_intrinsics_pixel_centres`) and of a mirrored one (:func:`mirror_intrinsics`).
"""

from __future__ import annotations

import inspect
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import numpy as np
from torch import Tensor
from torch.utils.data import Dataset

from undemon.errors import ConfigError

__all__ = [
    "GENERIC_ARGS",
    "SCORED_GROUND_TRUTH",
    "StereoDataset",
    "check_options",
    "dataset_target",
    "mirror_intrinsics",
    "option_names",
    "resize_intrinsics_pixel_centres",
]

#: Constructor arguments the DataModule passes itself; the data config's dataset node may not set them.
GENERIC_ARGS: tuple[str, ...] = ("root", "split_file", "height", "width", "num_frames", "with_gt")
#: Ground truth the model scores in validation and test (depth errors, snippet pose errors); a dataset
#: with none of it (a stereo folder's ``disp/``, which ``eval.py`` scores) is validated by its
#: reconstruction loss, its samples loaded without ground truth.
SCORED_GROUND_TRUTH: frozenset[str] = frozenset({"depth", "poses"})


class StereoDataset(Dataset, ABC):
    """Base class of every dataset the DataModule builds (the contract in the module docstring)."""

    #: The ground truth its samples carry with ``with_gt``: any of ``depth``, ``disparity``, ``poses``.
    ground_truth_kinds: ClassVar[frozenset[str]] = frozenset()
    #: What ``root`` holds, named in the error when it is missing.
    root_layout: ClassVar[str] = "the dataset's folder"
    #: ``False``: without a split list the training set is every sample under ``root``.
    needs_split: ClassVar[bool] = True
    #: The synthetic world's sub-folder in this dataset's layout (``None``: the world has none) and
    #: the split lists the world writes there by stage (relative to that sub-folder).
    synthetic_tree: ClassVar[str | None] = None
    synthetic_splits: ClassVar[Mapping[str, str | None]] = {}
    #: Where the ground truth comes from, as the reports state it (e.g. ``lidar_x``, ``disp_noc_0``).
    ground_truth_source: str = "none"

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def __getitem__(self, index: int) -> dict[str, Tensor]: ...

    @abstractmethod
    def camera(self, index: int) -> tuple[np.ndarray, tuple[int, int], float]:
        """``(K at network resolution (3,3), native (H, W), baseline in m)`` of sample ``index``, without
        decoding its images (the training camera stored in the checkpoint)."""

    def check_files(self) -> None:
        """Resolve every file of every sample now (``data.check_files``), so a missing one fails at
        set-up rather than mid-epoch. Nothing to check by default."""

    def gt_depth(self, index: int) -> Tensor | None:
        """Ground-truth depth ``H_n,W_n`` (m, 0 = none) of sample ``index`` without its images, for the
        "train set mean" baseline; ``None`` without depth ground truth."""
        return None

    @classmethod
    def check_options(cls, options: Mapping[str, Any], prefix: str) -> None:
        """Raise :class:`ConfigError` naming ``<prefix>.<key>`` for an option the constructor cannot take
        (:func:`check_options`); subclasses add checks of their values."""
        check_options(cls, options, prefix)


# --------------------------------------------------------------- intrinsics of resized, mirrored images
def resize_intrinsics_pixel_centres(
    K: np.ndarray, native_size: tuple[int, int], size: tuple[int, int]
) -> np.ndarray:
    """Rescale ``(3,3)`` intrinsics from ``native_size`` to ``size`` (both ``(H, W)``) for an image file
    resized to the network size (the network pyramid uses
    :func:`undemon.geometry.scale_intrinsics_corner_origin` instead).

    Pixel centres at integer coordinates and an area / ``align_corners=False`` resize give
    ``fx' = fx·W/W_n``, ``cx' = (cx + 0.5)·W/W_n - 0.5`` (and the same for y with H).
    """
    sy, sx = size[0] / native_size[0], size[1] / native_size[1]
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 0] *= sx
    out[0, 1] *= sx
    out[0, 2] = (out[0, 2] + 0.5) * sx - 0.5
    out[1, 1] *= sy
    out[1, 2] = (out[1, 2] + 0.5) * sy - 0.5
    return out


def mirror_intrinsics(K: np.ndarray, width: int) -> np.ndarray:
    """Intrinsics of the horizontally flipped image: ``x' = W - 1 - x`` gives ``cx' = W - 1 - cx``."""
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 2] = width - 1 - out[0, 2]
    return out


# ------------------------------------------------------------------------------------- the options
def dataset_target(cls: type) -> str:
    """The ``_target_`` that names ``cls`` (``module.QualName``)."""
    return f"{cls.__module__}.{cls.__qualname__}"


def _parameters(cls: type) -> dict[str, inspect.Parameter]:
    """The constructor's named arguments, their annotations evaluated."""
    return {
        name: p
        for name, p in inspect.signature(cls, eval_str=True).parameters.items()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }


def option_names(cls: type) -> tuple[str, ...]:
    """A dataset class's options: its constructor's arguments but :data:`GENERIC_ARGS`."""
    return tuple(name for name in _parameters(cls) if name not in GENERIC_ARGS)


def check_options(cls: type, options: Mapping[str, Any], prefix: str) -> None:
    """Check a dataset node's options against ``cls.__init__``: every key is an argument the DataModule
    does not pass itself (:data:`GENERIC_ARGS`), every argument without a default is given, and a value
    matches its annotation where that is a plain type, a ``Literal`` or a union of them.

    Raises:
        ConfigError: naming ``<prefix>.<key>`` and what was expected.
    """
    params = _parameters(cls)
    own = option_names(cls)
    for key, value in options.items():
        if key in GENERIC_ARGS:
            raise ConfigError(f"{prefix}.{key}", "set by the DataModule from the data config, not an option")
        if key not in params:
            raise ConfigError(
                f"{prefix}.{key}",
                f"not an argument of {cls.__name__} (its options: {', '.join(own) or 'none'})",
            )
        expected = _mismatch(params[key].annotation, value)
        if expected is not None:
            raise ConfigError(f"{prefix}.{key}", f"{cls.__name__} expects {expected}, got {value!r}")
    for name in own:
        if params[name].default is inspect.Parameter.empty and name not in options:
            raise ConfigError(f"{prefix}.{name}", f"required by {cls.__name__}")


def _mismatch(annotation: Any, value: Any) -> str | None:
    """What ``annotation`` expects when ``value`` does not match it, else ``None`` (also for annotations
    this check does not read, e.g. ``Path`` or containers)."""
    if annotation in (None, Any, inspect.Parameter.empty):
        return None
    origin = typing.get_origin(annotation)
    if origin is Literal:
        allowed = typing.get_args(annotation)
        return None if value in allowed else f"one of {allowed}"
    if origin in (typing.Union, types.UnionType):
        options = [_mismatch(a, value) for a in typing.get_args(annotation)]
        return None if any(o is None for o in options) else " or ".join(o for o in options if o)
    if annotation is type(None):
        return None if value is None else "null"
    if annotation is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        return None if ok else "a number"
    if annotation in _TYPE_NAMES:
        ok = isinstance(value, annotation) and not (annotation is int and isinstance(value, bool))
        return None if ok else _TYPE_NAMES[annotation]
    return None


_TYPE_NAMES: dict[type, str] = {int: "an integer", str: "a string", bool: "true or false"}

"""What every evaluation protocol shares: the DispNet pass over a dataset, the job a protocol runs on, its
result and the deferred output files.

A protocol (``undemon.eval.protocols.<name>``) is a :class:`Protocol`: its schema (the ``eval`` node,
:data:`undemon.config.PROTOCOLS`), the dataset class it reads (``eval.py`` switches the synthetic world to
that dataset's tree), which net it scores and a ``run`` function that turns a :class:`Job` into a
:class:`Result`. :func:`undemon.eval.runner.evaluate` writes the result's files only once every number
has been computed, so a failing run leaves none of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader

from undemon.config import EvalRuntimeConfig, ProtocolConfig
from undemon.data.base import StereoDataset
from undemon.data.datasets import collate
from undemon.eval.published import PublishedTable
from undemon.inference import predict_disparity, prepare_dispnet, resolve_device
from undemon.io import atomic_open, atomic_write_bytes
from undemon.kitti.splits import SplitEntry
from undemon.report import csv_text, dict_rows

#: A deferred output file: called with its final path once every number has been computed.
Writer = Callable[[Path], None]


def bytes_writer(data: bytes) -> Writer:
    return lambda path: atomic_write_bytes(path, data)


def csv_writer(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> Writer:
    return bytes_writer(csv_text(columns, dict_rows(rows, columns)).encode())


def npy_writer(array: Tensor) -> Writer:
    data = array.numpy().astype(np.float32)

    def write(path: Path) -> None:
        with atomic_open(path) as handle:
            np.save(handle, data)

    return write


def numbers(values: Mapping[str, Tensor | float]) -> dict[str, float]:
    return {k: float(v) for k, v in values.items()}


@dataclass
class Job:
    """The inputs every protocol gets."""

    root: Path
    #: ``None`` only for a protocol that needs no split (a stereo folder: every pair with ground truth).
    split_file: Path | None
    #: The parsed split lines (empty for a stereo folder, whose lists are plain file names).
    entries: list[SplitEntry]
    size: tuple[int, int]
    #: The data config's dataset options (e.g. ``image_ext``) for the protocol's dataset.
    dataset_options: Mapping[str, Any]
    #: The protocol's schema instance (``eval``).
    settings: Any
    runtime: EvalRuntimeConfig
    timing: dict[str, float]


@dataclass
class Result:
    """What a protocol computed: metrics, counts, table rows (ours) and files to write."""

    metrics: dict[str, float]
    counts: dict[str, int]
    rows: list[dict[str, Any]]
    #: The published tables our rows compare with (the one at our settings is shown, if any).
    published: Sequence[PublishedTable]
    columns: Sequence[str]
    files: dict[str, Writer]
    #: More markdown after the comparison table, and more entries of ``eval_metrics.json``.
    markdown: str = ""
    report: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Protocol:
    """One evaluation protocol."""

    #: Its schema (the ``eval`` node of ``eval.py``).
    settings: type[ProtocolConfig]
    #: The dataset class it reads: real data must be of it; the synthetic world switches to its tree.
    dataset: type[StereoDataset]
    #: ``(net, job) -> Result``.
    run: Callable[[nn.Module, Job], Result]
    #: The settings it applies, in words, for the title of ``metrics.md`` (cap, crop, GT, scaling).
    describe: Callable[[Any], str]
    #: Scores PoseNet (the net ``run`` gets) instead of DispNet.
    scores_posenet: bool = False
    #: ``False``: without a split file every sample with ground truth is evaluated.
    needs_split: bool = True


# --------------------------------------------------------------------------------------------------
# The DispNet pass
# --------------------------------------------------------------------------------------------------


@torch.no_grad()
def predict_disparities(
    dispnet: nn.Module,
    loader: DataLoader,
    device: torch.device,
    post_process: bool,
    backend: str = "auto",
    precision: str = "32-true",
) -> tuple[Tensor, Tensor | None, list[dict[str, Any]]]:
    """Finest-scale left disparities ``[N, H, W]`` (fraction of width, model resolution) in split order,
    with the network behind ``backend`` in ``precision`` (:func:`undemon.inference.prepare_dispnet`).

    Returns ``(raw, post-processed or None, per-sample extras)``; extras keep each batch's non-image keys
    (focal, baseline, GT tensors) for the metrics, indexed like the disparities.
    """
    net = prepare_dispnet(dispnet, device, backend, precision)
    raw: dict[int, Tensor] = {}
    processed: dict[int, Tensor] = {}
    extras: dict[int, dict[str, Any]] = {}
    for batch in loader:
        left = batch["left"].to(device)
        disp = predict_disparity(net, left)
        if post_process:
            pp = predict_disparity(net, left, post_process=True, disp=disp)
        for i, index in enumerate(batch["index"].tolist()):
            raw[index] = disp[i].cpu()
            if post_process:
                processed[index] = pp[i].cpu()
            extras[index] = {k: v[i] for k, v in batch.items() if k not in ("left", "right")}
    order = sorted(raw)
    return (
        torch.stack([raw[i] for i in order]),
        torch.stack([processed[i] for i in order]) if post_process else None,
        [extras[i] for i in order],
    )


def model_pass(
    dispnet: nn.Module, dataset: StereoDataset, job: Job
) -> tuple[Tensor, Tensor | None, list[dict[str, Any]]]:
    """:func:`predict_disparities` over ``dataset`` (files checked first), timed as ``model_pass``."""
    dataset.check_files()
    started = time.perf_counter()
    runtime = job.runtime
    loader = DataLoader(
        dataset,
        batch_size=runtime.batch_size,
        shuffle=False,
        num_workers=runtime.num_workers,
        collate_fn=collate,
    )
    out = predict_disparities(
        dispnet,
        loader,
        resolve_device(runtime.device),
        job.settings.post_process,
        runtime.backend,
        runtime.precision,
    )
    job.timing["model_pass"] = time.perf_counter() - started
    return out


def disparity_result(
    job: Job,
    metrics: dict[str, float],
    counts: dict[str, int],
    per_image: Writer,
    disparities: tuple[Tensor, Tensor | None],
    published: Sequence[PublishedTable],
    columns: Sequence[str],
) -> Result:
    """The result of a DispNet protocol: our one table row, ``per_image.csv`` and, with
    ``save_predictions``, ``disparities.npy`` (+ ``disparities_pp.npy``)."""
    files = {"per_image.csv": per_image}
    if job.runtime.save_predictions:
        raw, processed = disparities
        files["disparities.npy"] = npy_writer(raw)
        if processed is not None:
            files["disparities_pp.npy"] = npy_writer(processed)
    row = {"method": job.runtime.method, "supervision": "MS", **metrics}
    return Result(metrics, counts, [row], published, columns, files)

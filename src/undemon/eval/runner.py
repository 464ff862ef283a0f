"""Evaluate trained networks on a split, following one published protocol, and write the results.

No Hydra in here: :func:`evaluate` takes the networks, the dataset root, the split file and an
:class:`~undemon.config.EvalConfig`; :func:`run_from_config` builds those from ``eval.py``'s config.
Four protocols:

* ``eigen`` (KITTI raw, e.g. the 697 Eigen test images): GT from the Velodyne scans (cached per split) or
  the dense depth maps; DispNet's finest left disparity → depth with the calibration's focal and baseline
  → :class:`~undemon.eval.metrics.DepthMetrics`;
* ``kitti_stereo`` (KITTI 2015 ``training``): ``disp_noc_0`` GT → :class:`~undemon.eval.stereo.StereoMetrics`;
* ``odometry``: PoseNet on every n-frame window of each sequence → snippet ATE / RE
  (:class:`~undemon.eval.pose.PoseMetrics`) and the chained full trajectory, with its whole-sequence
  errors (:func:`~undemon.eval.pose.sequence_metrics`);
* ``stereo_folder`` (your own rig, :mod:`undemon.data.stereo_folder` with ``disp/``): ground-truth
  disparity in pixels → EPE, bad-1/2/3 px and D1 (:class:`~undemon.eval.stereo.DisparityMetrics`).

Files written into ``output_dir`` (each atomically, and only once every number has been computed, so a
failing run leaves none of them): ``eval_metrics.json`` (metrics, counts, split file, data root, every
setting), ``per_image.csv`` (``per_snippet.csv`` for odometry), ``metrics.md`` (our row under the
paper's), ``disparities.npy`` (+ ``disparities_pp.npy``) with ``save_predictions``; for odometry
``trajectory_<seq>_{pred,gt}.{tum,kitti}.txt``, ``trajectory_<seq>.png`` and, with
``eval.sequence_metrics``, ``sequence_metrics.csv`` (whole-sequence ATE / RPE / t_rel / r_rel per sequence,
also in ``eval_metrics.json["sequences"]`` and under the table of ``metrics.md``).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset

from undemon.checkpoint import build_nets
from undemon.config import PROTOCOL_MODES, DataConfig, EvalConfig, to_dataclass
from undemon.data.datamodule import dataset_root, prepare_synthetic_world, split_path
from undemon.data.datasets import KittiRawDataset, KittiStereo2015Dataset, collate
from undemon.data.stereo_folder import StereoFolderDataset
from undemon.errors import ConfigError, DataError
from undemon.eval.metrics import DepthMetrics
from undemon.eval.pose import (
    PoseMetrics,
    chain_steps,
    evo_missing_reason,
    plot_trajectory_png,
    sequence_metrics,
    snippet_poses,
    steps_from_windows,
    window_from_sources,
    window_snippet,
    write_kitti_trajectory,
    write_tum_trajectory,
)
from undemon.eval.published import PublishedRow, published_rows
from undemon.eval.stereo import DisparityMetrics, StereoMetrics
from undemon.geometry import pose_vec_to_mat
from undemon.inference import (
    disparity_to_depth_at_gt,
    predict_disparity,
    prepare_dispnet,
    resolve_device,
)
from undemon.io import atomic_open, atomic_write_bytes
from undemon.kitti.files import ImageExt, load_image, read_poses, read_times, resolve_image
from undemon.kitti.frames import source_offsets, target_position
from undemon.kitti.layout import OdometryLayout
from undemon.kitti.lidar import GtLocation, cached_gt_depths, ground_truth_depth, gt_cache_path
from undemon.kitti.splits import SplitEntry, parse_split_file
from undemon.report import (
    DEPTH_METRIC_NAMES,
    DISPARITY_METRIC_NAMES,
    POSE_METRIC_NAMES,
    SEQUENCE_METRIC_NAMES,
    STEREO_METRIC_NAMES,
    comparison_table,
    csv_text,
    dict_rows,
    format_value,
    label,
    markdown_table,
)

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------------------------------
# Model pass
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
    net = prepare_dispnet(dispnet, device, backend, precision, prefix="eval.")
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


def _loader(dataset: Dataset, settings: EvalConfig) -> DataLoader:
    return DataLoader(
        dataset,
        batch_size=settings.batch_size,
        shuffle=False,
        num_workers=settings.num_workers,
        collate_fn=collate,
    )


# --------------------------------------------------------------------------------------------------
# Odometry windows
# --------------------------------------------------------------------------------------------------


class OdometryWindows(Dataset):
    """Every n-frame window ``k … k+n-1`` of one odometry sequence at network resolution.

    Item k = ``{"images": [n, 3, H, W]`` in time order, ``"index": k}``.
    """

    def __init__(
        self, root: Path, sequence: str, frames: Sequence[int], n: int, size: tuple[int, int], ext: ImageExt
    ) -> None:
        layout = OdometryLayout(root)
        self.paths = [resolve_image(layout.image_stem(sequence, 2, f), ext) for f in frames]
        self.n = n
        self.size = size

    def __len__(self) -> int:
        return len(self.paths) - self.n + 1

    def __getitem__(self, k: int) -> dict[str, Tensor]:
        images = torch.stack([load_image(p, self.size) for p in self.paths[k : k + self.n]])
        return {"images": images, "index": torch.tensor(k)}


def sequence_frames(listed: Sequence[int], num_poses: int, split_file: Path, sequence: str) -> list[int]:
    """Frames of one sequence to evaluate: the listed range, plus the frame after it when it has a pose.

    monodepth2's odometry lists name pairs ``(i, i+1)`` and stop one before the last pose (1590 lines for
    the 1591 frames of sequence 09); a list naming every frame is read as it is.
    """
    first, last = min(listed), max(listed)
    if sorted(listed) != list(range(first, last + 1)):
        raise DataError(split_file, f"sequence {sequence}: the listed frames must be consecutive")
    if last >= num_poses:
        raise DataError(
            split_file, f"sequence {sequence}: frame {last} listed, the pose file has {num_poses}"
        )
    return list(range(first, min(last + 1, num_poses - 1) + 1))


@torch.no_grad()
def predict_windows(posenet: nn.Module, windows: OdometryWindows, settings: EvalConfig) -> list[Tensor]:
    """Per window ``[n, 4, 4]``: ``T_{target→frame i}`` (identity at the target), from PoseNet.

    PoseNet input = ``[target, source_1, …]`` with the sources in :func:`source_offsets` order, output
    i = pose vector of ``T_{target→source_i}`` (docs/design.md).
    """
    device = resolve_device(settings.device, "eval.device")
    posenet = posenet.to(device).eval()
    offsets = source_offsets(windows.n)
    target = target_position(windows.n)
    out: list[Tensor] = []
    loader = DataLoader(windows, batch_size=settings.batch_size, num_workers=settings.num_workers)
    for batch in loader:
        images = batch["images"].to(device)  # B, n, 3, H, W
        inputs = torch.cat([images[:, target]] + [images[:, target + o] for o in offsets], dim=1)
        mats = pose_vec_to_mat(posenet(inputs).double()).cpu()  # B, n-1, 4, 4
        out += list(window_from_sources(mats, windows.n))
    return out


# --------------------------------------------------------------------------------------------------
# Output files
# --------------------------------------------------------------------------------------------------

#: A deferred output file: called with its final path once every number has been computed.
Writer = Callable[[Path], None]


def _bytes_writer(data: bytes) -> Writer:
    return lambda path: atomic_write_bytes(path, data)


def _csv_writer(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> Writer:
    return _bytes_writer(csv_text(columns, dict_rows(rows, columns)).encode())


def _npy_writer(array: Tensor) -> Writer:
    data = array.numpy().astype(np.float32)

    def write(path: Path) -> None:
        with atomic_open(path) as handle:
            np.save(handle, data)

    return write


def _numbers(values: Mapping[str, Tensor | float]) -> dict[str, float]:
    return {k: float(v) for k, v in values.items()}


@dataclass
class _Result:
    """What a protocol computed: metrics, counts, table rows (ours) and files to write."""

    metrics: dict[str, float]
    counts: dict[str, int]
    rows: list[dict[str, Any]]
    published: Sequence[PublishedRow]
    columns: Sequence[str]
    files: dict[str, Writer]
    #: More markdown after the comparison table, and more entries of ``eval_metrics.json``.
    markdown: str = ""
    report: dict[str, Any] = field(default_factory=dict)


def _timestamps(path: Path, count: int) -> np.ndarray:
    """``times.txt`` (one float per frame), or ``i / 10`` s (KITTI's 10 Hz) when the file is missing."""
    if not path.is_file():
        return np.arange(count) / 10.0
    return read_times(path, count)


# --------------------------------------------------------------------------------------------------
# The three protocols
# --------------------------------------------------------------------------------------------------


@dataclass
class _Job:
    """The inputs every protocol needs."""

    root: Path
    #: ``None`` only for a stereo folder evaluated on every pair with ground truth.
    split_file: Path | None
    #: The parsed split lines (empty for a stereo folder, whose lists are plain file names).
    entries: list[SplitEntry]
    size: tuple[int, int]
    image_ext: ImageExt
    settings: EvalConfig
    timing: dict[str, float]


def _model_pass(
    dispnet: nn.Module, dataset: KittiRawDataset | KittiStereo2015Dataset | StereoFolderDataset, job: _Job
) -> tuple[Tensor, Tensor | None, list[dict[str, Any]]]:
    """:func:`predict_disparities` over ``dataset`` (files checked first), timed as ``model_pass``."""
    dataset.check_files()
    started = time.perf_counter()
    settings = job.settings
    out = predict_disparities(
        dispnet,
        _loader(dataset, settings),
        resolve_device(settings.device, "eval.device"),
        settings.post_process,
        settings.backend,
        settings.precision,
    )
    job.timing["model_pass"] = time.perf_counter() - started
    return out


def _disparity_result(
    job: _Job,
    metrics: dict[str, float],
    counts: dict[str, int],
    per_image: Writer,
    disparities: tuple[Tensor, Tensor | None],
    published: Sequence[PublishedRow],
    columns: Sequence[str],
) -> _Result:
    """The result of a DispNet protocol (eigen, kitti_stereo): our one table row, ``per_image.csv`` and,
    with ``save_predictions``, ``disparities.npy`` (+ ``disparities_pp.npy``)."""
    settings = job.settings
    files = {"per_image.csv": per_image}
    if settings.save_predictions:
        raw, processed = disparities
        files["disparities.npy"] = _npy_writer(raw)
        if processed is not None:
            files["disparities_pp.npy"] = _npy_writer(processed)
    row = {"method": settings.method, "supervision": "MS", **metrics}
    return _Result(metrics, counts, [row], published, columns, files)


def _eval_eigen(dispnet: nn.Module, job: _Job) -> _Result:
    settings = job.settings
    assert job.split_file is not None
    started = time.perf_counter()
    locations = [GtLocation.from_entry(job.root, entry) for entry in job.entries]
    if settings.gt_cache_dir is not None:
        cache = gt_cache_path(settings.gt_cache_dir, job.split_file, job.root, settings.gt_source)
        gts = cached_gt_depths(locations, cache, settings.gt_source)
    else:
        gts = [ground_truth_depth(location, settings.gt_source) for location in locations]
    job.timing["ground_truth"] = time.perf_counter() - started

    dataset = KittiRawDataset(job.root, job.split_file, *job.size, image_ext=job.image_ext)
    raw, processed, extras = _model_pass(dispnet, dataset, job)

    started = time.perf_counter()
    metric = DepthMetrics(
        settings.crop, settings.min_depth, settings.max_depth, settings.median_scaling, keep_per_image=True
    )
    disps = processed if processed is not None else raw
    for i, (disp, gt, extra) in enumerate(zip(disps, gts, extras, strict=True)):
        native = (int(extra["native_size"][0]), int(extra["native_size"][1]))
        if gt.shape != native:
            # A dense map has the size it was stored at: one of another size would be compared with a
            # prediction resized to it, silently.
            where = locations[i].dense_path if settings.gt_source == "dense" else locations[i].velo_path
            raise DataError(where, f"GT map is {gt.shape[0]}x{gt.shape[1]}, expected {native[0]}x{native[1]}")
        gt_depth = torch.from_numpy(gt)
        focal, baseline = float(extra["native_focal"]), float(extra["baseline"])
        depth = disparity_to_depth_at_gt(disp, (gt_depth.shape[0], gt_depth.shape[1]), focal, baseline)
        metric.update([depth], [gt_depth], index=[i])
    metrics = _numbers(metric.compute())
    job.timing["evaluation"] = time.perf_counter() - started

    rows = [
        {**row, "folder": entry.folder, "frame": entry.frame}
        for row, entry in zip(metric.per_image(), job.entries, strict=True)
    ]
    return _disparity_result(
        job,
        metrics,
        metric.counts(),
        _csv_writer(rows, ["index", "folder", "frame", *DEPTH_METRIC_NAMES]),
        (raw, processed),
        published_rows("eigen", settings.max_depth),
        DEPTH_METRIC_NAMES,
    )


def _eval_stereo(dispnet: nn.Module, job: _Job) -> _Result:
    settings = job.settings
    dataset = KittiStereo2015Dataset(
        job.root, job.split_file, *job.size, image_ext=job.image_ext, with_gt=True
    )
    raw, processed, extras = _model_pass(dispnet, dataset, job)

    started = time.perf_counter()
    metric = StereoMetrics(settings.min_depth, settings.max_depth, keep_per_image=True)
    disps = processed if processed is not None else raw
    for i, (disp, extra) in enumerate(zip(disps, extras, strict=True)):
        baseline = (
            settings.stereo_baseline if settings.stereo_baseline is not None else float(extra["baseline"])
        )
        metric.update(
            [disp], [extra["gt_disp"]], focal=float(extra["gt_focal"]), baseline=baseline, index=[i]
        )
    metrics = _numbers(metric.compute())
    job.timing["evaluation"] = time.perf_counter() - started

    rows = [
        {**row, "image": f"{entry.frame:06d}_10"}
        for row, entry in zip(metric.per_image(), job.entries, strict=True)
    ]
    return _disparity_result(
        job,
        metrics,
        metric.counts(),
        _csv_writer(rows, ["index", "image", *STEREO_METRIC_NAMES]),
        (raw, processed),
        published_rows("kitti_stereo"),
        STEREO_METRIC_NAMES,
    )


def _eval_stereo_folder(dispnet: nn.Module, job: _Job) -> _Result:
    dataset = StereoFolderDataset(job.root, *job.size, split_file=job.split_file, with_gt=True)
    raw, processed, extras = _model_pass(dispnet, dataset, job)

    started = time.perf_counter()
    metric = DisparityMetrics(keep_per_image=True)
    disps = processed if processed is not None else raw
    for i, (disp, extra) in enumerate(zip(disps, extras, strict=True)):
        metric.update([disp], [extra["gt_disp"]], index=[i])
    metrics = _numbers(metric.compute())
    job.timing["evaluation"] = time.perf_counter() - started

    rows = [{**row, "image": name} for row, name in zip(metric.per_image(), dataset.names, strict=True)]
    # Without a split list the pairs without a disp/ file are left out: the report counts them.
    counts = {**metric.counts(), "num_without_gt": dataset.num_without_gt}
    return _disparity_result(
        job,
        metrics,
        counts,
        _csv_writer(rows, ["index", "image", *DISPARITY_METRIC_NAMES]),
        (raw, processed),
        (),
        DISPARITY_METRIC_NAMES,
    )


def _eval_odometry(posenet: nn.Module, job: _Job) -> _Result:
    settings, length = job.settings, job.settings.snippet_length
    assert job.split_file is not None
    missing = evo_missing_reason() if settings.sequence_metrics else None
    if missing:
        raise ConfigError("eval.sequence_metrics", f"{missing} (or set eval.sequence_metrics=false)")
    sequences: dict[str, dict[str, Any]] = {}
    num_frames = int(cast(int, posenet.num_frames))
    target = target_position(num_frames)
    metric = PoseMetrics(keep_per_image=True)
    snippet_info: list[dict[str, Any]] = []
    metric_row: dict[str, Any] = {"method": f"{settings.method} (metric)", "supervision": "MS"}
    aligned_row: dict[str, Any] = {"method": f"{settings.method} (scale-aligned)", "supervision": "MS"}
    files: dict[str, Writer] = {}
    job.timing["model_pass"] = 0.0
    by_sequence: dict[str, list[SplitEntry]] = {}
    for entry in job.entries:
        by_sequence.setdefault(entry.folder, []).append(entry)
    for sequence, entries in sorted(by_sequence.items()):
        poses = read_poses(OdometryLayout(job.root).poses(sequence))
        frames = sequence_frames([e.frame for e in entries], len(poses), job.split_file, sequence)
        if len(frames) < max(num_frames, length):
            raise DataError(
                job.split_file, f"sequence {sequence}: {len(frames)} frames, fewer than one snippet"
            )
        gt = snippet_poses(poses[frames[0] :], 0, len(frames))  # GT in the first evaluated frame

        started = time.perf_counter()
        windows = predict_windows(
            posenet,
            OdometryWindows(job.root, sequence, frames, num_frames, job.size, job.image_ext),
            settings,
        )
        job.timing["model_pass"] += time.perf_counter() - started
        trajectory = chain_steps(steps_from_windows(windows, target))
        starts = range(len(frames) - length + 1)
        if length == num_frames:
            # SfMLearner: each snippet is one network pass, not a chain of passes.
            pred_snippets = torch.stack([window_snippet(w) for w in windows])
        else:
            pred_snippets = torch.stack([snippet_poses(trajectory, s, length) for s in starts])
        gt_snippets = torch.stack([snippet_poses(gt, s, length) for s in starts])
        per_sequence = PoseMetrics()
        per_sequence.update(gt_snippets, pred_snippets)
        values = _numbers(per_sequence.compute())
        metric_row.update({f"{sequence}/t_ate": values["ate_metric"], f"{sequence}/r_ate": values["re"]})
        aligned_row.update({f"{sequence}/t_ate": values["ate_aligned"], f"{sequence}/r_ate": values["re"]})
        metric.update(gt_snippets, pred_snippets, index=[len(snippet_info) + s for s in starts])
        snippet_info += [{"sequence": sequence, "start_frame": frames[s]} for s in starts]

        stamps = _timestamps(OdometryLayout(job.root).times(sequence), len(poses))[frames]
        if settings.sequence_metrics:
            started = time.perf_counter()
            values = sequence_metrics(gt, trajectory, stamps, settings.segment_lengths, settings.segment_step)
            sequences[sequence] = {"frames": len(frames), **values}
            job.timing["sequence_metrics"] = job.timing.get("sequence_metrics", 0.0) + (
                time.perf_counter() - started
            )
            _warn_undefined(sequence, values, settings.segment_lengths)
        name = f"trajectory_{sequence}"
        files[f"{name}_pred.tum.txt"] = partial(write_tum_trajectory, timestamps=stamps, poses=trajectory)
        files[f"{name}_gt.tum.txt"] = partial(write_tum_trajectory, timestamps=stamps, poses=gt)
        files[f"{name}_pred.kitti.txt"] = partial(write_kitti_trajectory, poses=trajectory)
        files[f"{name}_gt.kitti.txt"] = partial(write_kitti_trajectory, poses=gt)
        files[f"{name}.png"] = partial(
            plot_trajectory_png,
            gt_xyz=gt[:, :3, 3],
            pred_xyz=trajectory[:, :3, 3],
            title=f"sequence {sequence}: ground truth vs chained prediction",
        )

    rows = [{**row, **info} for row, info in zip(metric.per_image(), snippet_info, strict=True)]
    files["per_snippet.csv"] = _csv_writer(rows, ["index", "sequence", "start_frame", *POSE_METRIC_NAMES])
    published = published_rows("odometry")
    columns = list(
        dict.fromkeys([k for row in published for k in row.values] + [k for k in metric_row if "/" in k])
    )
    markdown, report = "", {}
    if sequences:
        names = ["frames", *SEQUENCE_METRIC_NAMES]
        files["sequence_metrics.csv"] = _csv_writer(
            [{"sequence": seq, **values} for seq, values in sequences.items()], ["sequence", *names]
        )
        table = markdown_table(
            ["sequence", *(label(n) for n in names)],
            [[seq, *(format_value(values[n]) for n in names)] for seq, values in sequences.items()],
        )
        lengths = ", ".join(f"{v:g}" for v in settings.segment_lengths)
        markdown = (
            "\n## Whole sequences (chained prediction)\n\n"
            f"ATE / RPE after Umeyama alignment (evo); t_rel / r_rel over {lengths} m segments every "
            f"{settings.segment_step} frames (KITTI devkit).\n\n{table}"
        )
        report = {"sequences": sequences}
    return _Result(
        _numbers(metric.compute()),
        metric.counts(),
        [metric_row, aligned_row],
        published,
        columns,
        files,
        markdown,
        report,
    )


def _warn_undefined(sequence: str, values: Mapping[str, Any], lengths: Sequence[float]) -> None:
    """Say why a whole-sequence metric has no value (it is written as ``null`` / ``-``)."""
    if values["t_rel"] is None:
        log.warning(
            "sequence %s: t_rel / r_rel undefined, its path (%.1f m) is shorter than the shortest segment "
            "(%g m; eval.segment_lengths)",
            sequence,
            values["length"],
            min(lengths),
        )
    if values["ate"] is None:
        log.warning(
            "sequence %s: ATE / RPE undefined, Umeyama alignment needs positions that do not lie on one line",
            sequence,
        )


def evaluate(
    dispnet: nn.Module | None,
    dataset_root: str | Path,
    split_file: str | Path | None,
    settings: EvalConfig,
    output_dir: str | Path,
    *,
    posenet: nn.Module | None = None,
    size: tuple[int, int] = (256, 512),
    image_ext: ImageExt = "auto",
    info: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the model pass and the protocol's metrics, then write the result files into ``output_dir``.

    Args:
        dispnet: the depth network (``eigen``/``kitti_stereo``/``stereo_folder``).
        dataset_root: the folder the split's lines are relative to (KITTI raw root, the KITTI 2015 root
            holding ``training/``, the odometry root holding ``sequences/`` and ``poses/``, the stereo
            folder).
        split_file: the split list (monodepth2, monodepth or odometry format; a stereo folder's list of
            left file names, or ``None`` for every pair of the folder with ground truth).
        settings: the protocol settings.
        output_dir: where the files go (created).
        posenet: the pose network (``odometry``).
        size: network input ``(H, W)`` (the checkpoint's).
        image_ext: ``png`` | ``jpg`` | ``auto``.
        info: extra provenance for ``eval_metrics.json`` (e.g. the checkpoint path, the data config).

    Returns:
        The content of ``eval_metrics.json``.

    Raises:
        DataError / ConfigError: bad input, named by file or key; no file is written then.
    """
    settings.validate()
    root = Path(dataset_root)
    split = None if split_file is None else Path(split_file)
    net = posenet if settings.protocol == "odometry" else dispnet
    if net is None:
        needed = "PoseNet" if settings.protocol == "odometry" else "DispNet"
        raise ConfigError("eval.protocol", f"{settings.protocol} needs a {needed}")
    folder = settings.protocol == "stereo_folder"
    if split is None and not folder:
        raise ConfigError("split", f"eval.protocol={settings.protocol} needs a split file")
    entries = [] if folder or split is None else parse_split_file(split)
    job = _Job(root, split, entries, size, image_ext, settings, {})
    runners = {
        "eigen": _eval_eigen,
        "kitti_stereo": _eval_stereo,
        "odometry": _eval_odometry,
        "stereo_folder": _eval_stereo_folder,
    }
    result = runners[settings.protocol](net, job)

    evaluated = result.counts.get("num_images", 0) + result.counts.get("num_skipped", 0)
    report: dict[str, Any] = {
        "protocol": settings.protocol,
        "metrics": result.metrics,
        "counts": result.counts,
        "split_file": None if split is None else str(split.resolve()),
        "data_root": str(root.resolve()),
        "num_split_lines": evaluated if folder else len(job.entries),
        "model_size": list(size),
        "settings": asdict(settings),
        **({"info": dict(info)} if info else {}),
        "timing_s": job.timing,
    }
    if settings.protocol == "odometry":
        report["table"] = result.rows
    report.update(result.report)
    if split is None:
        title = f"# {settings.protocol} evaluation: {evaluated} pairs of {root} with ground truth\n\n"
    else:
        title = f"# {settings.protocol} evaluation: {report['num_split_lines']} lines of {split.name}\n\n"
    table = title + comparison_table(result.rows, published=result.published, columns=result.columns)
    table += result.markdown
    files = {
        **result.files,
        "metrics.md": _bytes_writer(table.encode()),
        "eval_metrics.json": _bytes_writer((json.dumps(report, indent=2) + "\n").encode()),
    }
    output_dir = Path(output_dir)
    for name, write in files.items():
        write(output_dir / name)
    return report


# --------------------------------------------------------------------------------------------------
# From a plain config (eval.py)
# --------------------------------------------------------------------------------------------------


def data_override_argv(argv: Sequence[str]) -> list[str]:
    """``eval.py``'s command line with ``data.KEY=V`` turned into ``++data_overrides.KEY=V`` when no
    ``data=<group>`` is chosen (the checkpoint's data config is then changed by them); else unchanged."""
    args = list(argv[1:])
    keys = [a.split("=", 1)[0].lstrip("+~") for a in args]
    if "data" in keys:
        return list(argv)
    out = [
        f"++data_overrides.{a.lstrip('+').split('.', 1)[1]}" if k.startswith("data.") else a
        for a, k in zip(args, keys, strict=True)
    ]
    return [argv[0], *out]


def _plain(node: Any) -> Any:
    """A config node as plain containers (resolved)."""
    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=True)
    return node


def run_from_config(cfg: DictConfig | Mapping[str, Any], output_dir: str | Path) -> dict[str, Any]:
    """``eval.py``'s job on its composed config (:class:`~undemon.config.EvalRunConfig`): ``ckpt_path``,
    ``data``, ``eval`` and optionally ``split`` (a split file overriding the data's test split).

    Without ``data`` (``null``, the default), the data the checkpoint was trained on is evaluated: its data
    config is in the checkpoint's ``hyper_parameters['data']`` (a checkpoint written before that was
    stored is a ConfigError naming ``data``). The data mode follows the protocol: the synthetic world has
    the three KITTI datasets, so synthetic data switches to the protocol's mode; real data must already be
    in that mode (``data=kitti_stereo`` for ``eval=kitti_stereo``, a stereo folder for
    ``eval=stereo_folder``). The split comes from the config alone (a stereo folder without one: every
    pair with ground truth); the synthetic world is generated only when it is missing (it is the data to
    evaluate). A ``data`` given in the config is checked against the protocol before the checkpoint is
    read.
    """
    settings: EvalConfig = to_dataclass(cfg["eval"], EvalConfig, "eval")
    settings.validate()
    checkpoint = Path(cfg["ckpt_path"])
    data_node = cfg.get("data")
    changes = _plain(cfg.get("data_overrides") or {})
    # Checked before the checkpoint is read: a mistyped data key or a data/protocol mismatch fails at once.
    if data_node is not None:
        _data_for_protocol(to_dataclass(data_node, DataConfig, "data"), settings.protocol)
    else:
        to_dataclass(changes, DataConfig, "data")
    dispnet, posenet, hparams = build_nets(checkpoint, need_posenet=settings.protocol == "odometry")
    data_source = "config"
    if data_node is None:
        stored, data_source = hparams.get("data"), "checkpoint"
        if stored is None:
            raise ConfigError(
                "data",
                f"{checkpoint} does not record the data it was trained on (written before checkpoints "
                "stored it): name the data, e.g. data=synthetic or data=kitti_eigen data.root=DIR",
            )
        data_node = OmegaConf.merge(_plain(stored), changes)
    data = _data_for_protocol(to_dataclass(data_node, DataConfig, "data"), settings.protocol)
    mode = data.mode
    data.height, data.width = int(hparams["height"]), int(hparams["width"])
    split = cfg.get("split") or split_path(data, "test")
    # A stereo folder without a test list: every pair that has a disp/ file.
    if split is None and mode != "stereo_folder":
        raise ConfigError("split", f"{mode} data has no default test split: set split=<split file>")
    prepare_synthetic_world(data)
    info = {
        "checkpoint": str(checkpoint.resolve()),
        "data": asdict(data),
        "data_from": data_source,
        "hyper_parameters": hparams,
    }
    return evaluate(
        dispnet,
        dataset_root(data),
        split,
        settings,
        output_dir,
        posenet=posenet,
        size=(data.height, data.width),
        image_ext=cast(ImageExt, data.image_ext),  # validated by DataConfig
        info=info,
    )


def _data_for_protocol(data: DataConfig, protocol: str) -> DataConfig:
    """``data`` in the protocol's mode (the synthetic world switches to it), validated.

    Raises:
        ConfigError: a stereo-folder protocol on the synthetic world, or real data in another mode than
            the protocol reads (naming the protocol that reads it).
    """
    mode = PROTOCOL_MODES[protocol]
    if data.synthetic is not None:
        if mode == "stereo_folder":
            raise ConfigError(
                "data", "eval=stereo_folder evaluates a folder of your own: data=stereo_folder data.root=DIR"
            )
        data.mode = mode
    data.validate()
    if data.mode != mode:
        hint = [f"eval={p}" for p, m in PROTOCOL_MODES.items() if m == data.mode]
        raise ConfigError(
            "data.mode",
            f"eval.protocol={protocol} reads {mode} data, but data.mode={data.mode}"
            + (f" ({hint[0]} evaluates that)" if hint else ""),
        )
    return data

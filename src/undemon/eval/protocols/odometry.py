"""``eval=odometry`` (paper Table 3): PoseNet on every n-frame window of each listed sequence -> snippet
ATE / RE (:class:`~undemon.eval.pose.PoseMetrics`) and the chained full trajectory, with its whole-sequence
errors (:func:`~undemon.eval.pose.sequence_metrics`). Files: ``per_snippet.csv``,
``trajectory_<seq>_{pred,gt}.{tum,kitti}.txt``, ``trajectory_<seq>.png`` and, with ``eval.sequence_metrics``,
``sequence_metrics.csv`` (also in ``eval_metrics.json["sequences"]`` and under the table of ``metrics.md``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset

from undemon.config import EvalRuntimeConfig, OdometryConfig
from undemon.data.datasets import KittiOdometryDataset
from undemon.errors import ConfigError, DataError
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
from undemon.eval.protocol import Job, Protocol, Result, Writer, csv_writer, numbers
from undemon.eval.published import ODOMETRY_TABLES, published_rows
from undemon.geometry import pose_vec_to_mat
from undemon.inference import resolve_device
from undemon.kitti.files import ImageExt, load_image, read_poses, read_times, resolve_image
from undemon.kitti.frames import source_offsets, target_position
from undemon.kitti.layout import OdometryLayout
from undemon.kitti.splits import SplitEntry
from undemon.report import POSE_METRIC_NAMES, SEQUENCE_METRIC_NAMES, format_value, label, markdown_table

log = logging.getLogger(__name__)


class OdometryWindows(Dataset):
    """Every n-frame window ``k … k+n-1`` of one odometry sequence at network resolution.

    Item k = ``{"images": [n, 3, H, W]`` in time order, ``"index": k}``.
    """

    def __init__(
        self,
        root: Path,
        sequence: str,
        frames: Sequence[int],
        n: int,
        size: tuple[int, int],
        image_ext: ImageExt = "auto",
    ) -> None:
        layout = OdometryLayout(root)
        self.paths = [resolve_image(layout.image_stem(sequence, 2, f), image_ext) for f in frames]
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
def predict_windows(posenet: nn.Module, windows: OdometryWindows, runtime: EvalRuntimeConfig) -> list[Tensor]:
    """Per window ``[n, 4, 4]``: ``T_{target→frame i}`` (identity at the target), from PoseNet.

    PoseNet input = ``[target, source_1, …]`` with the sources in :func:`source_offsets` order, output
    i = pose vector of ``T_{target→source_i}`` (docs/design.md).
    """
    device = resolve_device(runtime.device)
    posenet = posenet.to(device).eval()
    offsets = source_offsets(windows.n)
    target = target_position(windows.n)
    out: list[Tensor] = []
    loader = DataLoader(windows, batch_size=runtime.batch_size, num_workers=runtime.num_workers)
    for batch in loader:
        images = batch["images"].to(device)  # B, n, 3, H, W
        inputs = torch.cat([images[:, target]] + [images[:, target + o] for o in offsets], dim=1)
        mats = pose_vec_to_mat(posenet(inputs).double()).cpu()  # B, n-1, 4, 4
        out += list(window_from_sources(mats, windows.n))
    return out


def _timestamps(path: Path, count: int) -> np.ndarray:
    """``times.txt`` (one float per frame), or ``i / 10`` s (KITTI's 10 Hz) when the file is missing."""
    if not path.is_file():
        return np.arange(count) / 10.0
    return read_times(path, count)


def run(posenet: nn.Module, job: Job) -> Result:
    settings: OdometryConfig = job.settings
    length = settings.snippet_length
    assert job.split_file is not None
    missing = evo_missing_reason() if settings.sequence_metrics else None
    if missing:
        raise ConfigError("eval.sequence_metrics", f"{missing} (or set eval.sequence_metrics=false)")
    sequences: dict[str, dict[str, Any]] = {}
    num_frames = int(cast(int, posenet.num_frames))
    target = target_position(num_frames)
    metric = PoseMetrics(keep_per_image=True)
    snippet_info: list[dict[str, Any]] = []
    method = job.runtime.method
    metric_row: dict[str, Any] = {"method": f"{method} (metric)", "supervision": "MS"}
    aligned_row: dict[str, Any] = {"method": f"{method} (scale-aligned)", "supervision": "MS"}
    files: dict[str, Writer] = {}
    job.timing["model_pass"] = 0.0
    # Of the odometry dataset's options only the image extension applies to the windows.
    image_ext = {k: v for k, v in job.dataset_options.items() if k == "image_ext"}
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
            OdometryWindows(job.root, sequence, frames, num_frames, job.size, **image_ext),
            job.runtime,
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
        values = numbers(per_sequence.compute())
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
    files["per_snippet.csv"] = csv_writer(rows, ["index", "sequence", "start_frame", *POSE_METRIC_NAMES])
    published = published_rows(ODOMETRY_TABLES, settings)
    columns = list(
        dict.fromkeys([k for row in published for k in row.values] + [k for k in metric_row if "/" in k])
    )
    markdown, report = "", {}
    if sequences:
        names = ["frames", *SEQUENCE_METRIC_NAMES]
        files["sequence_metrics.csv"] = csv_writer(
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
    return Result(
        numbers(metric.compute()),
        metric.counts(),
        [metric_row, aligned_row],
        ODOMETRY_TABLES,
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


def describe(settings: OdometryConfig) -> str:
    return f"GT poses, {settings.snippet_length}-frame snippets, scale-aligned and metric ATE"


ODOMETRY = Protocol(
    settings=OdometryConfig, dataset=KittiOdometryDataset, run=run, describe=describe, scores_posenet=True
)

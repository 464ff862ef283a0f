"""``eval=eigen`` (paper Table 1): KITTI raw depth on a split (e.g. the 697 Eigen test images).

Ground truth from the Velodyne scans (cached per split file and GT source under ``gt_cache_dir``) or the
dense depth maps, as ``eval.gt_source`` says; DispNet's finest left disparity -> depth with each image's
calibration focal and baseline -> :class:`~undemon.eval.metrics.DepthMetrics` with ``eval.crop``,
``eval.min_depth``/``max_depth`` and ``eval.median_scaling`` (the keys training validation reads too).
"""

from __future__ import annotations

import time

import torch
from torch import nn

from undemon.config import EigenConfig
from undemon.data.datasets import KittiRawDataset
from undemon.errors import DataError
from undemon.eval.metrics import DepthMetrics, describe_depth_protocol
from undemon.eval.protocol import Job, Protocol, Result, csv_writer, disparity_result, model_pass, numbers
from undemon.eval.published import EIGEN_TABLES
from undemon.inference import disparity_to_depth_at_gt
from undemon.kitti.lidar import GtLocation, cached_gt_depths, ground_truth_depth, gt_cache_path
from undemon.report import DEPTH_METRIC_NAMES


def run(dispnet: nn.Module, job: Job) -> Result:
    settings: EigenConfig = job.settings
    assert job.split_file is not None
    started = time.perf_counter()
    locations = [GtLocation.from_entry(job.root, entry) for entry in job.entries]
    cache_dir = job.runtime.gt_cache_dir
    if cache_dir is not None:
        cache = gt_cache_path(cache_dir, job.split_file, job.root, settings.gt_source)
        gts = cached_gt_depths(locations, cache, settings.gt_source)
    else:
        gts = [ground_truth_depth(location, settings.gt_source) for location in locations]
    job.timing["ground_truth"] = time.perf_counter() - started

    dataset = KittiRawDataset(job.root, job.split_file, *job.size, **job.dataset_options)
    raw, processed, extras = model_pass(dispnet, dataset, job)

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
    metrics = numbers(metric.compute())
    job.timing["evaluation"] = time.perf_counter() - started

    rows = [
        {**row, "folder": entry.folder, "frame": entry.frame}
        for row, entry in zip(metric.per_image(), job.entries, strict=True)
    ]
    return disparity_result(
        job,
        metrics,
        metric.counts(),
        csv_writer(rows, ["index", "folder", "frame", *DEPTH_METRIC_NAMES]),
        (raw, processed),
        EIGEN_TABLES,
        DEPTH_METRIC_NAMES,
    )


def describe(settings: EigenConfig) -> str:
    return describe_depth_protocol(settings, settings.gt_source)


EIGEN = Protocol(settings=EigenConfig, dataset=KittiRawDataset, run=run, describe=describe)

"""``eval=kitti_stereo`` (paper Table 2): KITTI 2015 ``training``, ``disp_noc_0`` ground truth ->
:class:`~undemon.eval.stereo.StereoMetrics` (D1-all and the depth errors, uncropped and unscaled: depth
from the calibration's focal and ``eval.stereo_baseline``, within ``eval.min_depth``/``max_depth``).
"""

from __future__ import annotations

import time

from torch import nn

from undemon.config import KittiStereoConfig
from undemon.data.datasets import KittiStereo2015Dataset
from undemon.eval.metrics import flip_text
from undemon.eval.protocol import Job, Protocol, Result, csv_writer, disparity_result, model_pass, numbers
from undemon.eval.published import KITTI_STEREO_TABLES
from undemon.eval.stereo import StereoMetrics
from undemon.report import STEREO_METRIC_NAMES


def run(dispnet: nn.Module, job: Job) -> Result:
    settings: KittiStereoConfig = job.settings
    assert job.split_file is not None
    dataset = KittiStereo2015Dataset(job.root, job.split_file, *job.size, with_gt=True, **job.dataset_options)
    raw, processed, extras = model_pass(dispnet, dataset, job)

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
    metrics = numbers(metric.compute())
    job.timing["evaluation"] = time.perf_counter() - started

    rows = [
        {**row, "image": f"{entry.frame:06d}_10"}
        for row, entry in zip(metric.per_image(), job.entries, strict=True)
    ]
    return disparity_result(
        job,
        metrics,
        metric.counts(),
        csv_writer(rows, ["index", "image", *STEREO_METRIC_NAMES]),
        (raw, processed),
        KITTI_STEREO_TABLES,
        STEREO_METRIC_NAMES,
    )


def describe(settings: KittiStereoConfig) -> str:
    baseline = "calibration" if settings.stereo_baseline is None else f"{settings.stereo_baseline:g} m"
    return (
        f"GT disp_noc_0, depth {settings.min_depth:g}-{settings.max_depth:g} m, baseline {baseline}, "
        f"no crop, calibrated scale{flip_text(settings.post_process)}"
    )


KITTI_STEREO = Protocol(
    settings=KittiStereoConfig, dataset=KittiStereo2015Dataset, run=run, describe=describe
)

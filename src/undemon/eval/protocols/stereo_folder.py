"""``eval=stereo_folder``: your own rig (:mod:`undemon.data.stereo_folder` with ``disp/``), ground-truth
disparity in pixels at its native size -> EPE, bad-1/2/3 px and D1
(:class:`~undemon.eval.stereo.DisparityMetrics`); without a split, every pair with a ``disp/`` file.

Each pair has both views here, so by default (``eval.semiglobal.enabled``) the scored disparity is the
pair's semi-global matching over the appearance error (:mod:`undemon.semiglobal`), DispNet's disparity
filling what no consistent neighbour covers; ``eval.semiglobal.enabled=false`` scores DispNet alone.
"""

from __future__ import annotations

import time

from torch import Tensor, nn

from undemon.config import LossConfig, StereoFolderConfig
from undemon.data.stereo_folder import StereoFolderDataset
from undemon.eval.metrics import flip_text
from undemon.eval.protocol import Job, Protocol, Result, csv_writer, disparity_result, model_pass, numbers
from undemon.eval.stereo import DisparityMetrics
from undemon.report import DISPARITY_METRIC_NAMES
from undemon.semiglobal import semiglobal_disparity
from undemon.terms import Photometric


def run(dispnet: nn.Module, job: Job) -> Result:
    dataset = StereoFolderDataset(
        job.root, *job.size, split_file=job.split_file, with_gt=True, **job.dataset_options
    )
    raw, processed, extras = model_pass(dispnet, dataset, job)
    disps = list(processed if processed is not None else raw)
    if job.settings.semiglobal.enabled:
        started = time.perf_counter()
        disps = [_match(dataset, i, disp, job.settings) for i, disp in enumerate(disps)]
        job.timing["semiglobal"] = time.perf_counter() - started

    started = time.perf_counter()
    metric = DisparityMetrics(keep_per_image=True)
    for i, (disp, extra) in enumerate(zip(disps, extras, strict=True)):
        metric.update([disp], [extra["gt_disp"]], index=[i])
    metrics = numbers(metric.compute())
    job.timing["evaluation"] = time.perf_counter() - started

    rows = [{**row, "image": name} for row, name in zip(metric.per_image(), dataset.names, strict=True)]
    # Without a split list the pairs without a disp/ file are left out: the report counts them.
    counts = {**metric.counts(), "num_without_gt": dataset.num_without_gt}
    return disparity_result(
        job,
        metrics,
        counts,
        csv_writer(rows, ["index", "image", *DISPARITY_METRIC_NAMES]),
        (raw, processed),
        (),
        DISPARITY_METRIC_NAMES,
    )


def _match(dataset: StereoFolderDataset, index: int, disp: Tensor, settings: StereoFolderConfig) -> Tensor:
    """Pair ``index``'s semi-global disparity (fraction of the width) with DispNet's ``disp`` as the fill,
    the appearance error with the paper's settings (the schema defaults of ``model.loss``)."""
    loss = LossConfig()
    left, right = dataset.pair(index, settings.semiglobal.scale)
    photometric = Photometric(loss.alpha, loss.charb_alpha, loss.charb_eps)
    return semiglobal_disparity(left[None], right[None], disp, settings.semiglobal, photometric)


def describe(settings: StereoFolderConfig) -> str:
    sg = settings.semiglobal
    method = (
        f"semi-global matching at {sg.scale:g}x native size seeded with DispNet"
        if sg.enabled
        else "DispNet alone"
    )
    return f"GT disp/ in px at native size, {method}, no crop, no scaling{flip_text(settings.post_process)}"


STEREO_FOLDER = Protocol(
    settings=StereoFolderConfig, dataset=StereoFolderDataset, run=run, describe=describe, needs_split=False
)

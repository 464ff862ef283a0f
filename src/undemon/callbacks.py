"""TensorBoard callbacks for the paper's figures and tables (configured under ``conf/callbacks/``).

- :class:`ReconstructionCurves`: one chart of the BIS and DISNet appearance losses.
- :class:`ImageGrids`: target view, BIS and DISNet reconstructions, colour-mapped disparity and error maps
  of a fixed validation batch, or of a fixed training batch in a fit without validation (Figures 4, 6).
- :class:`MetricTable`: the depth metrics of every validation (and test) as a markdown table in
  TensorBoard and as ``metrics_table.csv`` / ``.md`` in the run folder.
- :class:`TrajectoryPlot`: odometry runs, the chained validation trajectory against the ground truth.
- :class:`RunClock`: the CPU and wall seconds of the fit at every validation, beside its metrics.

Under DDP every rank runs the hooks but only global rank zero writes, and files are replaced atomically,
so a crash never leaves a half-written table. Without a :class:`TensorBoardLogger` (e.g. ``logger=csv``,
or ``fast_dev_run``, which drops loggers) the TensorBoard parts do nothing.
"""

from __future__ import annotations

import csv
import io
import logging
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.fabric.utilities.apply_func import move_data_to_device
from lightning.pytorch.loggers import TensorBoardLogger
from lightning.pytorch.utilities import rank_zero_warn
from lightning.pytorch.utilities.types import STEP_OUTPUT
from torch import Tensor

from undemon.data.datasets import source_offsets
from undemon.errors import DataError
from undemon.eval.pose import chain_steps, trajectory_image
from undemon.io import atomic_write_text
from undemon.machine import MachineUsage, live_children_cpu_seconds
from undemon.report import DEPTH_METRIC_NAMES, POSE_METRIC_NAMES, label, markdown_table
from undemon.viz import colorize, error_map, make_grid, per_sample_percentile

log = logging.getLogger(__name__)

RECONSTRUCTION_CURVES: Final[dict[str, list[str]]] = {
    stage: [f"{stage}/recon_bis", f"{stage}/recon_dis"] for stage in ("train", "val")
}
"""Default charts of :class:`ReconstructionCurves`: chart title → the scalar tags drawn in it."""


def _tensorboard(trainer: pl.Trainer) -> Any | None:
    """The ``SummaryWriter`` of the trainer's first TensorBoard logger, or ``None`` if it has none."""
    for logger in trainer.loggers:
        if isinstance(logger, TensorBoardLogger):
            return logger.experiment
    return None


class ReconstructionCurves(pl.Callback):
    """Draw the appearance losses of the bilinear sampler and of DISNet in one TensorBoard chart.

    The model logs each loss as its own scalar (``train/recon_bis``, ``train/recon_dis`` and the ``val/``
    ones); TensorBoard would put each in its own chart. This callback registers a *custom scalars* layout
    (the "Custom Scalars" tab) with one multi-line chart per entry of ``charts``. Tags that a model does
    not log (DISNet's with ``model=d``) simply have no line. (The paper's Figure 5, ``recon_bis`` of the
    BIS-only model against the BIS + DISNet model over a sweep's seeds, is drawn by
    ``docs/figures/ablation_figures.py`` from the sweep's event files.)

    Args:
        charts: chart title → scalar tags; defaults to :data:`RECONSTRUCTION_CURVES` (a train and a val
            chart).
        category: the collapsible section of the Custom Scalars tab that holds the charts.
    """

    def __init__(
        self,
        charts: Mapping[str, Sequence[str]] | None = None,
        category: str = "reconstruction loss (BIS vs DIS)",
    ) -> None:
        # Copy into plain containers: Hydra passes DictConfig/ListConfig, which the writer cannot serialise.
        self.charts = {str(k): [str(t) for t in v] for k, v in (charts or RECONSTRUCTION_CURVES).items()}
        self.category = category

    def layout(self) -> dict[str, dict[str, list[Any]]]:
        """``add_custom_scalars`` layout: ``{category: {chart title: ["Multiline", tag regexes]}}``."""
        # The plugin matches each entry as a regular expression; anchoring it keeps "train/recon_dis" from
        # also drawing any tag that merely starts with it.
        return {
            self.category: {
                title: ["Multiline", [f"^{re.escape(tag)}$" for tag in tags]]
                for title, tags in self.charts.items()
            }
        }

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        writer = _tensorboard(trainer)
        if writer is not None and trainer.is_global_zero:
            writer.add_custom_scalars(self.layout())


def _first_samples(batch: Any, n: int) -> Any:
    """The first ``n`` samples of a collated batch, detached and on the CPU.

    Tensors are cut along dim 0; lists (per-sample values such as ``gt_depth``) keep their first ``n``
    items; mappings recurse; anything else is kept as is.
    """
    if isinstance(batch, Tensor):
        return batch[:n].detach().cpu() if batch.ndim else batch.detach().cpu()
    if isinstance(batch, Mapping):
        return {k: _first_samples(v, n) for k, v in batch.items()}
    if isinstance(batch, list):
        return [v.detach().cpu() if isinstance(v, Tensor) else v for v in batch[:n]]
    return batch


def reconstruction_grids(
    out: Mapping[str, Tensor],
    max_images: int | None = None,
    disp_cmap: str = "magma",
    error_cmap: str = "turbo",
) -> dict[str, Tensor]:
    """Build the image grids of one ``reconstruct`` output: one column per sample, one row per image.

    Args:
        out: ``UnDEMoN.reconstruct`` output. Images ``B,3,H,W`` in [0, 1]: ``target_{v}``, ``bis_{v}``
            and, when the model has a DISNet, ``dis_{v}`` for ``v`` in ``left``/``right``;
            ``disp_{v}``: ``B,1,H,W``; with a PoseNet ``temporal_target`` / ``temporal_recon``.
        max_images: at most this many columns.
        disp_cmap, error_cmap: colour maps of the disparity and of the error rows.

    Returns:
        ``{"left": grid, "right": grid[, "temporal": grid]}``, each grid ``3,H',W'``. View rows: target,
        BIS reconstruction, [DIS reconstruction], disparity, |target − BIS|, [|target − DIS|]. Temporal
        rows: target, reconstruction from the neighbouring frame(s), |target − reconstruction|.
        The error rows of one sample share one colour range (0 to the 95th percentile of both), so BIS
        and DIS errors can be compared by colour.
    """
    grids: dict[str, Tensor] = {}
    for view in ("left", "right"):
        target = out[f"target_{view}"]
        recons = [out[f"bis_{view}"]] + ([out[f"dis_{view}"]] if f"dis_{view}" in out else [])
        errors = [error_map(target, r) for r in recons]
        # DISNet has no output activation: show its image clipped to [0, 1], but measure the raw error.
        recons = [r.clamp(0.0, 1.0) for r in recons]
        grids[view] = make_grid(
            [
                target,
                *recons,
                colorize(out[f"disp_{view}"], cmap=disp_cmap),
                *_colorize_shared(errors, error_cmap),
            ],
            max_images=max_images,
        )
    if "temporal_target" in out:
        target, recon = out["temporal_target"], out["temporal_recon"]
        grids["temporal"] = make_grid(
            [target, recon, *_colorize_shared([error_map(target, recon)], error_cmap)], max_images=max_images
        )
    return grids


def _colorize_shared(errors: Sequence[Tensor], cmap: str) -> list[Tensor]:
    """Colour-map ``B,1,H,W`` error maps with one range per sample, common to all maps."""
    # Concatenating along the width makes the per-sample percentile cover every map of that sample.
    vmax = per_sample_percentile(torch.cat(list(errors), dim=3), 95.0)
    return [colorize(e, vmin=0.0, vmax=vmax, cmap=cmap) for e in errors]


def has_validation(trainer: pl.Trainer) -> bool:
    """Whether this fit validates at all: a validation loader with at least one batch (known from
    ``on_train_start``, when Lightning has set the validation loader up)."""
    batches = trainer.num_val_batches
    total = sum(batches) if isinstance(batches, list) else batches
    return bool(trainer.enable_validation) and total > 0


class ImageGrids(pl.Callback):
    """Log reconstruction grids of a fixed batch: of validation every ``every_n_epochs`` validations,
    or, in a fit without validation (a stereo folder without ``val_split``, ``limit_val_batches=0``), of
    training every ``train_every_n_steps`` optimizer steps and at the end of training.

    With validation, the first validation batch (from the sanity check when there is one) is cached on
    the CPU, so every grid shows the same scenes and their improvement over training can be followed.
    Without it, the fixed batch is the first ``max_images`` samples of the training set, collated by the
    training loader and not augmented (the same images after a resume). The grids
    (:func:`reconstruction_grids`) go to TensorBoard as ``<prefix>/left``, ``/right`` and, with a
    PoseNet, ``/temporal``, at the trainer's global step; a text ``<prefix>/legend`` names the rows.
    ``<prefix>`` is ``tag_prefix`` for validation grids and ``train_tag_prefix`` for training grids.

    Args:
        every_n_epochs: log after validations number N, 2N, … (the sanity check does not count). Counted
            per validation run, so it also works with ``val_check_interval`` validations inside an epoch.
        max_images: samples (columns) per grid.
        tag_prefix: TensorBoard tag prefix of the validation grids.
        disp_cmap, error_cmap: colour maps (:data:`undemon.viz.CMAPS`).
        train_every_n_steps: without validation, log every N optimizer steps; ``None`` = at the
            trainer's ``val_check_interval`` when that is a step count, else at each training epoch end.
        train_tag_prefix: TensorBoard tag prefix of the training grids.

    The LightningModule must provide ``reconstruct(batch) -> dict[str, Tensor]`` (see
    :func:`reconstruction_grids` for the keys).
    """

    def __init__(
        self,
        every_n_epochs: int = 1,
        max_images: int = 4,
        tag_prefix: str = "val_images",
        disp_cmap: str = "magma",
        error_cmap: str = "turbo",
        train_every_n_steps: int | None = None,
        train_tag_prefix: str = "train_images",
    ) -> None:
        if every_n_epochs < 1 or max_images < 1:
            raise ValueError(
                f"every_n_epochs and max_images must be >= 1, got {every_n_epochs}, {max_images}"
            )
        if train_every_n_steps is not None and train_every_n_steps < 1:
            raise ValueError(f"train_every_n_steps must be >= 1 or None, got {train_every_n_steps}")
        self.every_n_epochs = every_n_epochs
        self.max_images = max_images
        self.tag_prefix = tag_prefix
        self.disp_cmap = disp_cmap
        self.error_cmap = error_cmap
        self.train_every_n_steps = train_every_n_steps
        self.train_tag_prefix = train_tag_prefix
        self._batch: Any = None
        self._validations = 0
        self._legend_written: set[str] = set()
        # Set in on_train_start: the fixed training batch when the fit does not validate, else None.
        self._train_batch: Any = None
        self._train_every: int | None = None
        self._last_train_step = -1

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        # Fail at start-up rather than after the first validation epoch.
        if not callable(getattr(pl_module, "reconstruct", None)):
            raise TypeError(
                f"ImageGrids needs {type(pl_module).__name__}.reconstruct(batch) -> dict[str, Tensor]"
            )

    # ---- validation grids --------------------------------------------------------------------------

    def on_validation_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: STEP_OUTPUT,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if (
            self._batch is None
            and batch_idx == 0
            and dataloader_idx == 0
            and trainer.is_global_zero
            and _tensorboard(trainer) is not None
        ):
            self._batch = _first_samples(batch, self.max_images)

    def on_validation_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        # Counted on every rank, so the count is the same everywhere and in a checkpoint from any rank.
        self._validations += 1
        if self._validations % self.every_n_epochs or self._batch is None:  # no batch: limit_val_batches=0
            return
        self._log(trainer, pl_module, self._batch, self.tag_prefix)

    # ---- training grids (fits without validation) -------------------------------------------------

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._train_batch = None
        if has_validation(trainer) or not trainer.is_global_zero or _tensorboard(trainer) is None:
            return
        loader = trainer.train_dataloader
        dataset = getattr(loader, "dataset", None)
        if dataset is None or not hasattr(dataset, "__len__"):
            rank_zero_warn("ImageGrids: the training loader has no sized dataset; no training grids")
            return
        samples = [dataset[i] for i in range(min(self.max_images, len(dataset)))]
        self._train_batch = loader.collate_fn(samples)
        every = self.train_every_n_steps
        if every is None:
            interval = trainer.val_check_interval
            every = interval if isinstance(interval, int) and not isinstance(interval, bool) else None
        self._train_every = every

    def on_train_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: STEP_OUTPUT,
        batch: Any,
        batch_idx: int,
    ) -> None:
        step = trainer.global_step
        if self._train_batch is not None and self._train_every and step % self._train_every == 0:
            self._log_train(trainer, pl_module)

    def on_train_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._train_batch is not None and self._train_every is None:
            self._log_train(trainer, pl_module)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        # The final weights, unless the last step was just logged.
        if self._train_batch is not None:
            self._log_train(trainer, pl_module)

    def _log_train(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.global_step != self._last_train_step:
            self._last_train_step = trainer.global_step
            self._log(trainer, pl_module, self._train_batch, self.train_tag_prefix)

    # ---- writing -----------------------------------------------------------------------------------

    def _log(self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Any, prefix: str) -> None:
        writer = _tensorboard(trainer)
        if not trainer.is_global_zero or writer is None:
            return
        was_training = pl_module.training
        pl_module.eval()  # the reconstructions of the weights as they are, without dropout/BN updates
        try:
            out = pl_module.reconstruct(move_data_to_device(batch, pl_module.device))  # type: ignore[operator]
        finally:
            pl_module.train(was_training)
        grids = reconstruction_grids(out, self.max_images, self.disp_cmap, self.error_cmap)
        for name, grid in grids.items():
            writer.add_image(f"{prefix}/{name}", grid.cpu(), global_step=trainer.global_step)
        if prefix not in self._legend_written:
            legend = _legend(out, self.disp_cmap, self.error_cmap)
            writer.add_text(f"{prefix}/legend", legend, global_step=trainer.global_step)
            self._legend_written.add(prefix)

    @property
    def state_key(self) -> str:
        # Unique per tag prefix, so several ImageGrids keep separate counters in one checkpoint.
        return self._generate_state_key(tag_prefix=self.tag_prefix)

    def state_dict(self) -> dict[str, Any]:
        return {"validations": self._validations}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._validations = int(state_dict["validations"])


def _legend(out: Mapping[str, Tensor], disp_cmap: str, error_cmap: str) -> str:
    """Markdown list naming the rows of each grid, top to bottom."""
    dis = "dis_left" in out
    view = [
        "target",
        "BIS reconstruction",
        *(["DISNet reconstruction"] if dis else []),
        f"disparity ({disp_cmap})",
    ]
    view += [f"|target − BIS| ({error_cmap})", *([f"|target − DISNet| ({error_cmap})"] if dis else [])]
    lines = [f"- **left**, **right**: {', '.join(view)}"]
    if "temporal_target" in out:
        temporal = [
            "target frame",
            "reconstruction from its neighbour(s)",
            f"|target − reconstruction| ({error_cmap})",
        ]
        lines.append(f"- **temporal**: {', '.join(temporal)}")
    return "Rows of each grid, top to bottom (one column per sample):\n\n" + "\n".join(lines)


class MetricTable(pl.Callback):
    """After every validation (and at the end of testing) record the metrics as a table.

    Reads ``<stage>/abs_rel`` … ``<stage>/a3`` from ``trainer.callback_metrics`` (or, for odometry data,
    whose stages log pose errors and no depth metrics, ``<stage>/ate_aligned``, ``ate_metric``, ``re``) and

    - logs a one-row markdown table as TensorBoard text ``<stage>/metric_table`` at the global step;
    - appends a row ``stage, epoch, step, abs_rel, …, a3`` (``…, ate_aligned, ate_metric, re``) to
      ``<output_dir>/<filename>.csv``;
    - rewrites ``<output_dir>/<filename>.md`` with every row of that CSV, columns in the paper's order.

    It runs in ``on_validation_end`` / ``on_test_end``, not in ``on_*_epoch_end``: Lightning calls the
    callbacks' epoch-end hook before the LightningModule's, so metrics the model logs in its own
    epoch-end hook would not be in ``callback_metrics`` yet. The CSV is the only state: a resumed run
    in the same folder keeps appending to it, and a validation row replaces the ``val`` rows at or after
    its step (left by the earlier run after its last checkpoint). Sanity-check validations are not
    recorded; if a metric is missing the row is skipped with a warning.

    Args:
        filename: file stem of the CSV and markdown files.
        output_dir: run folder; ``None`` means ``trainer.default_root_dir``.
    """

    def __init__(self, filename: str = "metrics_table", output_dir: str | Path | None = None) -> None:
        self.filename = filename
        self.output_dir = None if output_dir is None else Path(output_dir)

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not trainer.sanity_checking:
            self._record(trainer, "val")

    def on_test_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._record(trainer, "test")

    @staticmethod
    def metric_set(callback_metrics: Mapping[str, Any], stage: str) -> tuple[str, ...]:
        """Names of the metrics to tabulate: pose errors when the stage logged those and no
        depth metrics (odometry data), else the depth metrics."""
        if f"{stage}/abs_rel" not in callback_metrics and f"{stage}/ate_aligned" in callback_metrics:
            return POSE_METRIC_NAMES
        return DEPTH_METRIC_NAMES

    @staticmethod
    def columns(metrics: tuple[str, ...] = DEPTH_METRIC_NAMES) -> list[str]:
        """CSV header for a metric set."""
        return ["stage", "epoch", "step", *metrics]

    def paths(self, trainer: pl.Trainer) -> tuple[Path, Path]:
        """``(csv_path, md_path)`` in the run folder."""
        root = self.output_dir if self.output_dir is not None else Path(trainer.default_root_dir)
        return root / f"{self.filename}.csv", root / f"{self.filename}.md"

    def _record(self, trainer: pl.Trainer, stage: str) -> None:
        if not trainer.is_global_zero:
            return
        metrics = self.metric_set(trainer.callback_metrics, stage)
        names = [f"{stage}/{key}" for key in metrics]
        missing = [n for n in names if n not in trainer.callback_metrics]
        if missing:
            rank_zero_warn(f"MetricTable: no {', '.join(missing)} in the logged metrics; {stage} row skipped")
            return
        values = [float(trainer.callback_metrics[n]) for n in names]
        row = [stage, str(trainer.current_epoch), str(trainer.global_step), *(f"{v:.10g}" for v in values)]

        csv_path, md_path = self.paths(trainer)
        rows = self._read_rows(csv_path, self.columns(metrics))
        if stage == "val":
            # Rows at or after this step were written by a run that went on past its last checkpoint
            # before it stopped; the resumed run redoes those validations.
            rows = [r for r in rows if r[0] != "val" or int(r[2]) < trainer.global_step]
        rows.append(row)
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerows([self.columns(metrics), *rows])
        atomic_write_text(csv_path, buffer.getvalue())
        atomic_write_text(md_path, self._markdown(rows, metrics))

        writer = _tensorboard(trainer)
        if writer is not None:
            writer.add_text(
                f"{stage}/metric_table", self._markdown([row], metrics), global_step=trainer.global_step
            )

    def _read_rows(self, path: Path, columns: list[str]) -> list[list[str]]:
        if not path.is_file():
            return []
        lines = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
        if not lines:
            return []
        header, *rows = lines
        if header != columns:
            raise DataError(path, f"unexpected header {header}, expected {columns}")
        return rows

    @staticmethod
    def _markdown(rows: Sequence[Sequence[str]], metrics: tuple[str, ...] = DEPTH_METRIC_NAMES) -> str:
        header = ["stage", "epoch", "step", *(label(key) for key in metrics)]
        return markdown_table(header, [[*r[:3], *(f"{float(v):.4f}" for v in r[3:])] for r in rows])


# -------------------------------------------------------------------------------------- trajectory
class TrajectoryPlot(pl.Callback):
    """Odometry runs: after every validation, the chained trajectory of the validation frames (PoseNet's
    ``T_{t→t+1}`` of each window, chained with :func:`~undemon.eval.pose.chain_steps`) against the ground
    truth, drawn top-down (:func:`~undemon.eval.pose.trajectory_image`) into TensorBoard as
    ``<tag_prefix>/<sequence>`` at the global step.

    It uses the longest run of consecutive frames of each validation sequence (the split lists' folder and
    frame of each sample); validation data without ``gt_poses`` or a model without PoseNet draw nothing.
    Under DDP the ranks' samples are gathered, so the plot covers the whole split. Does nothing without a
    TensorBoard logger.

    Args:
        tag_prefix: TensorBoard tag prefix.
        size: image side in pixels.
    """

    def __init__(self, tag_prefix: str = "val_trajectory", size: int = 480) -> None:
        self.tag_prefix = tag_prefix
        self.size = size
        self._steps: list[tuple[int, Tensor, Tensor]] = []  # (split index, GT step, predicted step)

    def on_validation_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._steps = []

    def on_validation_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: STEP_OUTPUT,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if trainer.sanity_checking or _tensorboard(trainer) is None:
            return
        if "gt_poses" not in batch or batch.get("sources") is None:
            return
        predict = getattr(pl_module, "predict_source_transforms", None)
        if not callable(predict) or not getattr(pl_module, "has_posenet", False):
            return
        num_frames = batch["gt_poses"].shape[1] + 1
        offsets = source_offsets(num_frames)
        if 1 not in offsets:
            return
        j = offsets.index(1)
        pred = predict(batch).cpu()
        gt = batch["gt_poses"].double().cpu()
        for i, index in enumerate(batch["index"].tolist()):
            self._steps.append((int(index), gt[i, j], pred[i, j]))

    def on_validation_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        steps = self._steps
        if trainer.world_size > 1 and torch.distributed.is_available() and torch.distributed.is_initialized():
            gathered: list[Any] = [None] * trainer.world_size
            torch.distributed.all_gather_object(gathered, steps)
            steps = [s for part in gathered for s in part]
        writer = _tensorboard(trainer)
        if not trainer.is_global_zero or writer is None or not steps:
            return
        for sequence, (gt_steps, pred_steps) in self.sequences(trainer, steps).items():
            gt, pred = chain_steps(torch.stack(gt_steps)), chain_steps(torch.stack(pred_steps))
            title = f"sequence {sequence}, step {trainer.global_step}: ground truth vs chained prediction"
            image = trajectory_image(gt[:, :3, 3], pred[:, :3, 3], title=title, size=self.size)
            array = torch.from_numpy(np.array(image)).permute(2, 0, 1)
            writer.add_image(f"{self.tag_prefix}/{sequence}", array, global_step=trainer.global_step)

    @staticmethod
    def sequences(
        trainer: pl.Trainer, steps: Sequence[tuple[int, Tensor, Tensor]]
    ) -> dict[str, tuple[list[Tensor], list[Tensor]]]:
        """Per sequence, the (GT, predicted) steps ``T_{t→t+1}`` of its longest run of consecutive frames.

        The frame of a sample comes from the validation dataset's split entries; without them (a custom
        datamodule) the samples are taken as one sequence of consecutive frames in split order.
        """
        dataset = getattr(getattr(trainer, "datamodule", None), "datasets", {}).get("val")
        entries = getattr(dataset, "entries", None)
        by_sequence: dict[str, dict[int, tuple[Tensor, Tensor]]] = {}
        for index, gt, pred in steps:
            sequence, frame = (entries[index].folder, entries[index].frame) if entries else ("val", index)
            by_sequence.setdefault(str(sequence), {})[int(frame)] = (gt, pred)
        out = {}
        for sequence, frames in sorted(by_sequence.items()):
            runs: list[list[int]] = []
            for frame in sorted(frames):
                if runs and frame == runs[-1][-1] + 1:
                    runs[-1].append(frame)
                else:
                    runs.append([frame])
            longest = max(runs, key=len)
            if len(longest) >= 2:
                out[sequence] = ([frames[f][0] for f in longest], [frames[f][1] for f in longest])
        return out


# ------------------------------------------------------------------------------------------ clock
class RunClock(pl.Callback):
    """Log how much the fit has cost so far at every validation, beside its metrics (same step):
    ``time/cpu_seconds`` (this process, its ended children and its running loader workers, since the fit
    started), ``time/validation_cpu_seconds`` (the part of it spent in validations, this one included)
    and ``time/wall_seconds``. With the ``val/`` metrics this gives learning per CPU-second of training
    (``benchmarks/time_to_quality.py``), however often a run validates. Rank zero logs its own process:
    under DDP each rank costs about as much.
    """

    def __init__(self) -> None:
        self._start: float | None = None
        self._start_wall = 0.0
        self._validation_start = 0.0
        self._validation_total = 0.0

    @staticmethod
    def _cpu_seconds() -> float:
        return MachineUsage.now().cpu_seconds + live_children_cpu_seconds()

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._start, self._start_wall, self._validation_total = self._cpu_seconds(), time.perf_counter(), 0.0

    def on_validation_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._validation_start = self._cpu_seconds()

    def on_validation_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking or self._start is None:
            return
        now = self._cpu_seconds()
        self._validation_total += now - self._validation_start
        values = {
            "time/cpu_seconds": now - self._start,
            "time/validation_cpu_seconds": self._validation_total,
            "time/wall_seconds": time.perf_counter() - self._start_wall,
        }
        # Through the module's logging: the same step as the val/ metrics of this validation.
        pl_module.log_dict(values, on_step=False, on_epoch=True, rank_zero_only=True)

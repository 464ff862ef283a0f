"""The progress display of a training run (``conf/callbacks/progress_bar.yaml``): :class:`StepProgress`,
one bar (or plain log lines off a terminal) over the whole run's optimizer steps, with the ETA of the run
and the latest validation metric."""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Any, Final

import lightning.pytorch as pl
from lightning.pytorch.callbacks import ProgressBar
from torch import Tensor

log = logging.getLogger(__name__)


def _duration(seconds: float) -> str:
    """``1h02m`` / ``3m05s`` / ``42s`` (``?`` for an unknown duration)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    hours, rest = divmod(s, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


def _number(value: float) -> str:
    return f"{value:.4g}"


class StepProgress(ProgressBar):
    """Progress of a step-based run: the whole run in one line, not an epoch at a time.

    * On a terminal (``mode=bar``, or ``auto`` when stdout is a terminal): one rich bar over the global
      optimizer steps, ``step N/M``, it/s, elapsed time and the ETA of the *whole* run, the bar's metrics
      (``train/total``) and the latest validation value of ``metric`` with its step; a transient bar per
      validation and test loop.
    * Elsewhere (``mode=lines``, or ``auto`` when stdout goes to a file: SLURM, nohup, CI): a plain log
      line every ``every_n_seconds`` (and at the last step):
      ``step 120/400 (30%) | train/total 0.4123 | 2.10 it/s | ETA 2m13s | elapsed 57s | val/abs_rel ...``.
    * Either way, one summary line per validation in the log (``validation at step 200: abs_rel 0.1592,
      ...``), written to the run's log file too.

    The total is ``trainer.max_steps`` (or Lightning's estimate from ``max_epochs``); a resumed run starts
    the bar at its restored step, and the rates count only the steps of this process. Only global rank 0
    shows anything.

    Args:
        mode: ``auto`` | ``bar`` | ``lines``.
        every_n_seconds: period of the plain lines (0: one per step).
        metric: the validation metric shown with the progress (``None``: the checkpoint callback's
            monitor, else ``val/abs_rel``).
        refresh_per_second: redraws of the bar.
    """

    MODES: Final[tuple[str, ...]] = ("auto", "bar", "lines")

    def __init__(
        self,
        mode: str = "auto",
        every_n_seconds: float = 30.0,
        metric: str | None = None,
        refresh_per_second: int = 4,
    ) -> None:
        super().__init__()
        if mode not in self.MODES:
            raise ValueError(f"StepProgress mode must be one of {self.MODES}, got {mode!r}")
        if every_n_seconds < 0:
            raise ValueError(f"every_n_seconds must be >= 0, got {every_n_seconds}")
        self.mode = mode
        self.every_n_seconds = float(every_n_seconds)
        self.metric = metric
        self.refresh_per_second = refresh_per_second
        self._enabled = True
        self._progress: Any = None
        self._train_task: Any = None
        self._eval_task: Any = None
        self._total: float = float("nan")
        self._start_step = 0
        self._start_time = 0.0
        self._last_line = (0.0, 0)  # (time, step) of the last plain line
        self._latest: tuple[int, float] | None = None  # (step, value) of the last validation
        self.lines: list[str] = []  # every plain or summary line written (for tests and notebooks)

    # -------------------------------------------------------------------------- ProgressBar API
    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    @property
    def is_enabled(self) -> bool:
        return self._enabled

    def print(self, *args: Any, **kwargs: Any) -> None:
        if self._progress is not None:
            self._progress.console.print(*args, **kwargs)
        else:
            print(*args, **kwargs)

    @property
    def uses_bar(self) -> bool:
        """Whether this run shows the rich bar (else plain lines)."""
        if self.mode != "auto":
            return self.mode == "bar"
        return sys.stdout.isatty()

    # ---------------------------------------------------------------------------------- helpers
    def _monitor(self, trainer: pl.Trainer) -> str:
        if self.metric:
            return self.metric
        monitor = getattr(trainer.checkpoint_callback, "monitor", None)
        return str(monitor) if monitor else "val/abs_rel"

    def _total_steps(self, trainer: pl.Trainer) -> float:
        if trainer.max_steps is not None and trainer.max_steps > 0:
            return float(trainer.max_steps)
        try:
            return float(trainer.estimated_stepping_batches)
        except Exception:  # an iterable of unknown length
            return float("inf")

    def _train_text(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> str:
        metrics = self.get_metrics(trainer, pl_module)
        parts = [f"{k} {_number(float(v))}" for k, v in metrics.items() if k != "v_num" and _is_number(v)]
        if self._latest is not None:
            parts.append(f"{self._monitor(trainer)} {_number(self._latest[1])} (step {self._latest[0]})")
        return " | ".join(parts)

    def _start_bar(self) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[speed]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"),
            refresh_per_second=self.refresh_per_second,
        )
        self._progress.start()

    def _stop_bar(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
            self._train_task = self._eval_task = None

    def _write_line(self, line: str, file_only_under_bar: bool = False) -> None:
        """Log ``line`` (console + the run's log file); under the bar, print it above the bar and send it
        to the log files only, so the console handler does not break the bar's redraw."""
        self.lines.append(line)
        if self._progress is None or not file_only_under_bar:
            log.info("%s", line)
            return
        self._progress.console.print(line)
        record = log.makeRecord(log.name, logging.INFO, __file__, 0, "%s", (line,), None)
        for handler in logging.getLogger().handlers + log.handlers:
            if isinstance(handler, logging.FileHandler):
                handler.handle(record)

    # ------------------------------------------------------------------------------------ hooks
    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self._enabled:
            return
        self._total = self._total_steps(trainer)
        self._start_step = trainer.global_step
        self._start_time = time.monotonic()
        self._last_line = (self._start_time, self._start_step)
        if self.uses_bar:
            self._start_bar()
            total = None if not math.isfinite(self._total) else self._total
            self._train_task = self._progress.add_task(
                "training", total=total, completed=self._start_step, speed="", info=""
            )
        else:
            total = "?" if not math.isfinite(self._total) else int(self._total)
            self._write_line(f"training: steps {self._start_step} -> {total}")

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if not self._enabled:
            return
        step, now = trainer.global_step, time.monotonic()
        done = step - self._start_step
        rate = done / max(now - self._start_time, 1e-9)
        if self._progress is not None and self._train_task is not None:
            self._progress.update(
                self._train_task,
                completed=step,
                speed=f"{rate:.2f} it/s" if done else "",
                info=self._train_text(trainer, pl_module),
            )
            return
        last = math.isfinite(self._total) and step >= self._total
        if now - self._last_line[0] < self.every_n_seconds and not last:
            return
        interval = (now - self._last_line[0], step - self._last_line[1])
        recent = interval[1] / interval[0] if interval[0] > 0 else rate
        eta = (self._total - step) / rate if rate > 0 else float("inf")
        total = "?" if not math.isfinite(self._total) else f"{int(self._total)}"
        percent = f" ({100.0 * step / self._total:.0f}%)" if math.isfinite(self._total) else ""
        parts = [f"step {step}/{total}{percent}", self._train_text(trainer, pl_module)]
        parts += [
            f"{recent:.2f} it/s",
            f"ETA {_duration(eta)}",
            f"elapsed {_duration(now - self._start_time)}",
        ]
        self._write_line(" | ".join(p for p in parts if p))
        self._last_line = (now, step)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self._enabled:
            return
        elapsed = time.monotonic() - self._start_time
        self._stop_bar()
        self._write_line(
            f"training done: {trainer.global_step - self._start_step} steps in {_duration(elapsed)}"
        )

    def _start_eval(self, description: str, total: float) -> None:
        if self._progress is None:
            return
        self._eval_task = self._progress.add_task(
            description, total=total if math.isfinite(total) else None, speed="", info=""
        )

    def _advance_eval(self) -> None:
        if self._progress is not None and self._eval_task is not None:
            self._progress.advance(self._eval_task)

    def _end_eval(self) -> None:
        if self._progress is not None and self._eval_task is not None:
            self._progress.remove_task(self._eval_task)
            self._eval_task = None

    def on_validation_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._enabled:
            label = "sanity check" if trainer.sanity_checking else "validation"
            self._start_eval(label, float(sum(trainer.num_val_batches)))

    def on_validation_batch_end(self, trainer: pl.Trainer, *args: Any, **kwargs: Any) -> None:
        if self._enabled:
            self._advance_eval()

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self._enabled:
            return
        self._end_eval()
        if trainer.sanity_checking:
            return
        values = {
            k.removeprefix("val/"): float(v)
            for k, v in trainer.callback_metrics.items()
            if k.startswith("val/") and _is_number(v)
        }
        monitor = self._monitor(trainer)
        if monitor in trainer.callback_metrics and _is_number(trainer.callback_metrics[monitor]):
            self._latest = (trainer.global_step, float(trainer.callback_metrics[monitor]))
        text = ", ".join(f"{k} {_number(v)}" for k, v in values.items()) or "no metrics logged"
        self._write_line(f"validation at step {trainer.global_step}: {text}", file_only_under_bar=True)

    def on_test_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._enabled:
            if self.uses_bar and self._progress is None:
                self._start_bar()
            self._start_eval("test", float(sum(trainer.num_test_batches)))

    def on_test_batch_end(self, trainer: pl.Trainer, *args: Any, **kwargs: Any) -> None:
        if self._enabled:
            self._advance_eval()

    def on_test_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._enabled:
            self._end_eval()
            self._stop_bar()

    def teardown(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        # An exception inside a loop must not leave the terminal in the bar's live mode.
        self._stop_bar()


def _is_number(value: Any) -> bool:
    if isinstance(value, Tensor):
        return value.numel() == 1
    return isinstance(value, (int, float)) and not isinstance(value, bool)

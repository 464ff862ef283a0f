"""End to end: a ``train.py`` run killed with SIGKILL and continued with ``resume=RUN_DIR`` ends with the
weights of an uninterrupted run, bit for bit, in the same run directory (issue 7)."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from train_cli import assert_same_weights, finish, load_checkpoint, run, run_dirs, start, train_cmd, wait_for

pytestmark = pytest.mark.slow

STEPS = 6


def _overrides(tiny_dataset: Path, log_dir: Path) -> list[str]:
    return [
        f"data.root={tiny_dataset}",
        f"paths.log_dir={log_dir}",
        "seed=5",
        f"trainer.max_steps={STEPS}",
        # 3 batches per epoch on the tiny world: the run crosses epochs and validates mid-way.
        "trainer.val_check_interval=3",
        "trainer.log_every_n_steps=1",
        # last.ckpt after every step, so the kill lands right after a checkpoint of some step k.
        "callbacks.model_checkpoint.every_n_train_steps=1",
    ]


def _train_steps(event_dir: Path) -> list[int]:
    acc = EventAccumulator(str(event_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return [event.step for event in acc.Scalars("train/total")]


def test_sigkill_then_resume_matches_uninterrupted_run(tiny_dataset: Path, tmp_path: Path) -> None:
    ref_logs, logs = tmp_path / "reference", tmp_path / "killed"
    # The reference and the run to kill train side by side (the CPU has two cores).
    reference = start(train_cmd(*_overrides(tiny_dataset, ref_logs)), tmp_path / "reference.log")
    victim = start(train_cmd(*_overrides(tiny_dataset, logs)), tmp_path / "killed.log")
    try:
        last = wait_for(lambda: next(logs.glob("train/runs/*/checkpoints/last.ckpt"), None), victim)
        victim.send_signal(signal.SIGKILL)
        status, _ = finish(victim, tmp_path / "killed.log")
    finally:
        if victim.poll() is None:
            victim.kill()
    assert status == -signal.SIGKILL
    (run_dir,) = run_dirs(logs)
    killed_at = load_checkpoint(last)["global_step"]  # atomic writes: always a complete file
    assert 1 <= killed_at < STEPS
    assert not (run_dir / "metrics.json").exists()

    status, out = run(train_cmd(f"resume={run_dir}", fast=False), tmp_path / "resumed.log")
    assert status == 0, out[-3000:]
    assert run_dirs(logs) == [run_dir], "resume must continue in the run's own directory"
    # A write the kill interrupted leaves a temporary file; the resumed run's next save removes it.
    assert not list(run_dir.glob("checkpoints/.*.undemon-partial"))
    result = json.loads((run_dir / "metrics.json").read_text())
    assert result["steps"] == STEPS and result["resumed_from"] == str(last)

    status, out = finish(reference, tmp_path / "reference.log")
    assert status == 0, out[-3000:]
    (ref_dir,) = run_dirs(ref_logs)
    # Tolerance 0: on the CPU with deterministic kernels, the same seed, the restored RNG streams and
    # the same remaining batches reproduce every floating-point operation.
    assert_same_weights(ref_dir / "checkpoints" / "last.ckpt", run_dir / "checkpoints" / "last.ckpt")
    assert result["test"] == json.loads((ref_dir / "metrics.json").read_text())["test"]

    # TensorBoard: one log directory, where the resumed run's curve continues from the checkpoint's step
    # (steps the killed run logged but had not flushed are lost: SummaryWriter flushes every flush_secs).
    assert {p.parent for p in run_dir.rglob("events.out.tfevents.*")} == {run_dir / "tensorboard"}
    after = {s for s in _train_steps(run_dir / "tensorboard") if s >= killed_at}
    assert after and after == {s for s in _train_steps(ref_dir / "tensorboard") if s >= killed_at}

"""Running ``python train.py`` as a subprocess, for the end-to-end tests (resume, DDP,
determinism, bad input). Not a test module: the tests import it (pytest puts tests/ on sys.path)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TypeVar

import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
TRAIN = REPO_ROOT / "train.py"

#: The smallest run that still trains, validates, checkpoints and tests: DispNet only, no baseline, no
#: image grids or progress bar (they cost time and print nothing the tests read). The final weights
#: are tested, so that two runs compare the same thing whatever "best" turns out to be.
FAST = (
    "experiment=smoke",
    "model=d",
    "baseline=false",
    "test_ckpt=last",
    "callbacks.image_grids=null",
    "callbacks.progress_bar=null",
    "trainer.enable_progress_bar=false",
)

T = TypeVar("T")


def train_cmd(*overrides: str, fast: bool = True) -> list[str]:
    """``python train.py`` with :data:`FAST` (unless ``fast=False``) and ``overrides``."""
    return [sys.executable, str(TRAIN), *(FAST if fast else ()), *overrides]


def start(
    cmd: Sequence[str], log: Path, new_session: bool = False, env: Mapping[str, str] | None = None
) -> subprocess.Popen[bytes]:
    """Start ``cmd`` with stdout and stderr into ``log`` (a file, so a chatty run cannot block on a pipe).

    ``new_session``: the command leads a process group of its own, so that it can be killed together
    with the processes it starts (the DDP ranks): ``os.killpg(proc.pid, signal.SIGKILL)``. ``env``: the
    environment of the command (default: this process's).
    """
    with log.open("wb") as out:
        return subprocess.Popen(
            list(cmd),
            cwd=log.parent,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=new_session,
            env=None if env is None else dict(env),
        )


def finish(proc: subprocess.Popen[bytes], log: Path, timeout: float = 900) -> tuple[int, str]:
    """Wait for ``proc``; its exit status and output."""
    try:
        proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, log.read_text(errors="replace")


def run_script(
    script: str, args: Sequence[str], cwd: Path, timeout: float = 900
) -> subprocess.CompletedProcess[str]:
    """``python <repo>/<script> <args>`` in ``cwd``, unbuffered, its output captured as text."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(REPO_ROOT / script), *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def run(
    cmd: Sequence[str], log: Path, timeout: float = 900, env: Mapping[str, str] | None = None
) -> tuple[int, str]:
    """Run ``cmd`` to the end; its exit status and output."""
    return finish(start(cmd, log, env=env), log, timeout)


def wait_for(probe: Callable[[], T | None], proc: subprocess.Popen[bytes], timeout: float = 900) -> T:
    """Poll ``probe`` until it returns something; fail if ``proc`` ends first or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = probe()
        if found is not None:
            return found
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (status {proc.returncode}) before the awaited file appeared")
        time.sleep(0.05)
    raise AssertionError(f"nothing appeared within {timeout} s")


def run_dirs(log_dir: Path) -> list[Path]:
    """The run directories ``train.py`` created under ``paths.log_dir``."""
    runs = log_dir / "train" / "runs"
    return sorted(p for p in runs.iterdir() if p.is_dir()) if runs.is_dir() else []


def load_checkpoint(path: Path) -> dict:
    # weights_only=True, as Lightning loads checkpoints: everything in them must pass that loader.
    return torch.load(path, map_location="cpu", weights_only=True)


def assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = load_checkpoint(a)["state_dict"], load_checkpoint(b)["state_dict"]
    assert wa.keys() == wb.keys()
    different = [k for k in wa if not torch.equal(wa[k], wb[k])]
    assert not different, f"{len(different)} tensors differ, e.g. {different[:3]}"

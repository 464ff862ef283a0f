"""Distributed training (issue 7): a 2-process CPU DDP run of ``train.py`` writes one run directory, a
2-process run killed with SIGKILL and resumed ends with the weights of an uninterrupted one, and the SLURM
launcher config composes."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pytest
from train_cli import (
    REPO_ROOT,
    assert_same_weights,
    finish,
    load_checkpoint,
    run,
    run_dirs,
    start,
    train_cmd,
    wait_for,
)


def _ddp_overrides(tiny_dataset: Path, log_dir: Path, strategy: str) -> list[str]:
    return [
        f"data.root={tiny_dataset}",
        f"paths.log_dir={log_dir}",
        "trainer=ddp_cpu",
        f"trainer.strategy={strategy}",
        # 6 training samples, 3 per rank: one batch of 2 per rank and epoch.
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "trainer.log_every_n_steps=1",
    ]


_runs: dict[str, tuple[Path, int, str]] = {}


def _ddp_run(strategy: str, tiny_dataset: Path, factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    """``(log dir, exit status, output)`` of one 2-rank run per strategy, shared by the tests below."""
    if strategy not in _runs:
        base = factory.mktemp(f"ddp_{strategy}")
        cmd = train_cmd(*_ddp_overrides(tiny_dataset, base / "logs", strategy))
        _runs[strategy] = (base / "logs", *run(cmd, base / "ddp.log"))
    return _runs[strategy]


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["ddp_spawn", "ddp"])
def test_two_process_cpu_ddp_writes_one_run_dir(
    tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory, strategy: str
) -> None:
    # ddp_spawn (trainer=ddp_cpu) starts the ranks inside the process; ddp re-runs train.py for rank 1
    # with hydra.run.dir set to rank 0's directory (Lightning's _SubprocessScriptLauncher).
    log_dir, status, out = _ddp_run(strategy, tiny_dataset, tmp_path_factory)
    assert status == 0, out[-3000:]

    (run_dir,) = run_dirs(log_dir)
    assert sorted(p.name for p in log_dir.iterdir()) == ["train"]  # no second tree for rank 1
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    checkpoints = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert len(checkpoints) == 2 and "last.ckpt" in checkpoints, checkpoints  # last + best, once
    assert {p.parent for p in run_dir.rglob("events.out.tfevents.*")} == {run_dir / "tensorboard"}
    assert not list(log_dir.parent.rglob("lightning_logs"))
    result = json.loads((run_dir / "metrics.json").read_text())
    assert result["steps"] == 2 and result["test"]
    assert out.count("wall time:") == 1, "only rank 0 reports"


@pytest.mark.slow
def test_ddp_test_metrics_equal_one_process_on_the_same_weights(
    tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    """The test metrics of a 2-rank run are those of one process on the same weights: the depth metrics
    are torchmetrics states summed over ranks, and every test image is counted once."""
    log_dir, status, out = _ddp_run("ddp_spawn", tiny_dataset, tmp_path_factory)
    assert status == 0, out[-3000:]
    (run_dir,) = run_dirs(log_dir)
    ddp = json.loads((run_dir / "metrics.json").read_text())["test"]

    # The same checkpoint tested by one process: resume a copy (training is already complete).
    single_dir = tmp_path / "single"
    shutil.copytree(run_dir, single_dir)
    (single_dir / "metrics.json").unlink()
    single_cmd = train_cmd(f"resume={single_dir}", "trainer=cpu", "trainer.strategy=auto", fast=False)
    status, out = run(single_cmd, tmp_path / "single.log")
    assert status == 0, out[-3000:]
    single = json.loads((single_dir / "metrics.json").read_text())["test"]
    assert single.keys() == ddp.keys()
    # Sums of per-image errors reach the same total in another order: float32 rounding only.
    for name in single:
        assert ddp[name] == pytest.approx(single[name], rel=1e-5), name


KILL_STEPS = 6


@pytest.mark.slow
def test_two_process_run_killed_with_sigkill_resumes_to_the_uninterrupted_weights(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    """Both ranks die at once (``killpg``: a node lost, a job cancelled), right after some step's
    checkpoint; ``resume=`` restarts both ranks (trainer.strategy=ddp re-runs train.py for rank 1) from
    it. Tolerance 0: gloo sums the two ranks' gradients in a fixed order, and each rank's RNG state and
    data position come back from the checkpoint (undemon.resilience), so every operation repeats."""

    def overrides(log_dir: Path) -> list[str]:
        return [
            *_ddp_overrides(tiny_dataset, log_dir, "ddp"),
            "seed=3",
            f"trainer.max_steps={KILL_STEPS}",
            "trainer.val_check_interval=3",
            # last.ckpt after every step: the kill lands right after a checkpoint of some step k.
            "callbacks.model_checkpoint.every_n_train_steps=1",
        ]

    ref_logs, logs = tmp_path / "reference", tmp_path / "killed"
    reference = start(train_cmd(*overrides(ref_logs)), tmp_path / "reference.log")
    victim = start(train_cmd(*overrides(logs)), tmp_path / "killed.log", new_session=True)
    try:
        last = wait_for(lambda: next(logs.glob("train/runs/*/checkpoints/last.ckpt"), None), victim)
        os.killpg(victim.pid, signal.SIGKILL)
        status, out = finish(victim, tmp_path / "killed.log")
    finally:
        if victim.poll() is None:
            os.killpg(victim.pid, signal.SIGKILL)
    assert status == -signal.SIGKILL, out[-3000:]
    (run_dir,) = run_dirs(logs)
    killed_at = load_checkpoint(last)["global_step"]
    assert 1 <= killed_at < KILL_STEPS and not (run_dir / "metrics.json").exists()

    status, out = run(train_cmd(f"resume={run_dir}", fast=False), tmp_path / "resumed.log")
    assert status == 0, out[-3000:]
    assert run_dirs(logs) == [run_dir]
    result = json.loads((run_dir / "metrics.json").read_text())
    assert result["steps"] == KILL_STEPS and result["resumed_from"] == str(last)
    # Both ranks ran again: rank 1 was re-launched with the resumed run's overrides.
    assert "train_ddp_process_1" in out or "Initializing distributed: GLOBAL_RANK: 1" in out, out[-3000:]

    status, out = finish(reference, tmp_path / "reference.log")
    assert status == 0, out[-3000:]
    (ref_dir,) = run_dirs(ref_logs)
    assert_same_weights(ref_dir / "checkpoints" / "last.ckpt", run_dir / "checkpoints" / "last.ckpt")
    assert result["test"] == json.loads((ref_dir / "metrics.json").read_text())["test"]


def test_slurm_launcher_config_composes() -> None:
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    import hydra
    from hydra import compose, initialize_config_dir

    import undemon.config  # noqa: F401  (the schemas and the run-dir resolver)

    overrides = [
        "hydra/launcher=slurm",
        "hparams_search=ablation",
        "trainer=ddp",
        "trainer.devices=4",
        "trainer.num_nodes=2",
        "hydra.launcher.partition=gpu",
    ]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=overrides, return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert (launcher.nodes, launcher.tasks_per_node, launcher.gpus_per_node) == (2, 4, 4)
    assert launcher.partition == "gpu" and launcher.max_num_timeout > 0
    assert launcher.submitit_folder.endswith("/.submitit/%j")
    assert str(cfg.hydra.mode) == "RunMode.MULTIRUN"
    assert cfg.hydra.sweeper.params.model == "d,d_dis,d_dis_p"
    # The launcher builds from it (submitting happens only in launch()).
    hydra.utils.instantiate(launcher)

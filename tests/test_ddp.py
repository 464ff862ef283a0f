"""Distributed training (issue 7): a 2-process CPU DDP run of ``train.py`` writes one run directory, and
the SLURM launcher config composes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from train_cli import REPO_ROOT, run, run_dirs, train_cmd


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

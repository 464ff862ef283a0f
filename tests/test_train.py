"""End to end: `run(cfg)` on the real configs and the tiny synthetic world, and `python train.py`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import undemon.config  # noqa: F401  (registers the schemas)
from undemon.model import UnDEMoN
from undemon.report import DEPTH_METRIC_NAMES
from undemon.train import run

REPO = Path(__file__).resolve().parents[1]
NETS = {"d": ["dispnet"], "d_dis": ["dispnet", "disnet"], "d_dis_p": ["dispnet", "disnet", "posenet"]}


def smoke_overrides(data_root: Path, steps: int = 4) -> list[str]:
    """The smoke experiment shrunk further: a few steps, one validation, small batches."""
    return [
        "experiment=smoke",
        f"data.root={data_root}",
        f"trainer.max_steps={steps}",
        f"trainer.val_check_interval={steps}",
        "trainer.log_every_n_steps=1",
        "trainer.enable_progress_bar=false",
        "data.batch_size=2",
    ]


@pytest.fixture
def compose_train(tmp_path: Path):
    def _compose(*overrides: str) -> DictConfig:
        GlobalHydra.instance().clear()
        with initialize(config_path="../conf", version_base="1.3"):
            cfg = compose(
                "train",
                overrides=[
                    f"paths.data_dir={tmp_path / 'data'}",
                    f"paths.log_dir={tmp_path / 'logs'}",
                    f"paths.output_dir={tmp_path / 'run'}",
                    *overrides,
                ],
                return_hydra_config=True,
            )
        HydraConfig().set_config(cfg)
        return cfg

    yield _compose
    GlobalHydra.instance().clear()


def check_outputs(run_dir: Path, model: str, gt_source: str = "lidar_x") -> dict:
    metrics = json.loads((run_dir / "metrics.json").read_text())
    for section in ("test", "baseline"):
        assert set(metrics[section]) == set(DEPTH_METRIC_NAMES), section
        assert all(isinstance(v, float) for v in metrics[section].values())
    assert metrics["model"] == model
    assert {"seed", "steps", "seconds"} <= set(metrics)
    # experiment=smoke keeps data=synthetic's Velodyne protocol (the default recipe uses dense GT).
    assert metrics["protocol"]["crop"] == "garg" and metrics["protocol"]["gt_source"] == gt_source
    assert metrics["machine"]["cpu_seconds"] > 0 and metrics["machine"]["cores"] == os.cpu_count()
    last = run_dir / "checkpoints" / "last.ckpt"
    assert last.is_file()
    ckpt = torch.load(last, weights_only=True)
    assert {k.split(".")[0] for k in ckpt["state_dict"]} == set(NETS[model])
    assert list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    return metrics


@pytest.mark.parametrize("model", ["d", "d_dis", "d_dis_p"])
def test_run_writes_metrics_and_checkpoints(
    compose_train, tiny_dataset: Path, tmp_path: Path, model: str
) -> None:
    cfg = compose_train(*smoke_overrides(tiny_dataset), f"model={model}")
    result = run(cfg)
    metrics = check_outputs(tmp_path / "run", model)
    assert metrics["steps"] == 4 == result["steps"]
    assert metrics["test"] == result["test"]
    # The best checkpoint (by val/abs_rel) was tested, and it rebuilds the same nets.
    assert result["best_ckpt"] and Path(result["best_ckpt"]).is_file()
    restored = UnDEMoN.load_from_checkpoint(result["best_ckpt"], weights_only=True)
    assert list(restored.nets()) == NETS[model]


def test_resume_continues_in_the_same_run_dir(compose_train, tiny_dataset: Path, tmp_path: Path) -> None:
    run(compose_train(*smoke_overrides(tiny_dataset, steps=2), "model=d"))
    run_dir = tmp_path / "run"
    events_before = set((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    cfg = compose_train(*smoke_overrides(tiny_dataset, steps=4), "model=d", f"resume={run_dir}")
    result = run(cfg)
    assert result["steps"] == 4
    assert result["resumed_from"] == str(run_dir / "checkpoints" / "last.ckpt")
    # Same TensorBoard directory: the curves continue (a new event file beside the old one).
    assert set((run_dir / "tensorboard").glob("events.out.tfevents.*")) > events_before
    assert not (run_dir / "tensorboard" / "version_1").exists()


def _train_py(args: list[str], tmp_path: Path, timeout: int = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [sys.executable, str(REPO / "train.py"), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_bad_config_prints_one_line_and_exits_1(tmp_path: Path) -> None:
    proc = _train_py(
        ["data.height=48", f"paths.log_dir={tmp_path / 'logs'}", f"paths.data_dir={tmp_path / 'data'}"],
        tmp_path,
    )
    assert proc.returncode == 1, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [lines[0]] and lines[0].startswith("error: config key 'data.height'"), proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not list((tmp_path / "logs").rglob("metrics.json"))


def test_resume_of_a_missing_run_fails_before_creating_anything(tmp_path: Path) -> None:
    missing = tmp_path / "logs" / "nope"
    proc = _train_py([f"resume={missing}", f"paths.log_dir={tmp_path / 'logs'}"], tmp_path)
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith("error: config key 'resume'")
    assert not missing.exists()


@pytest.mark.slow
def test_train_py_subprocess_smoke(tiny_dataset: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "smoke_run"
    proc = _train_py(
        [
            *smoke_overrides(tiny_dataset),
            "model=d_dis_p",
            f"paths.log_dir={tmp_path / 'logs'}",
            f"hydra.run.dir={run_dir}",
        ],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    check_outputs(run_dir, "d_dis_p")
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert "tensorboard --logdir" in proc.stdout
    assert "train set mean" in proc.stdout


@pytest.mark.slow
def test_multirun_gives_every_job_its_own_run_dir(tiny_dataset: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    proc = _train_py(
        ["-m", *smoke_overrides(tiny_dataset, steps=2), "model=d,d_dis", f"hydra.sweep.dir={sweep}"], tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    # Each job's directory is named by its overrides (a path's "/" made "_", so it stays one directory).
    jobs = sorted(p for p in sweep.iterdir() if (p / "metrics.json").is_file())
    assert len(jobs) == 2
    for job, model in zip(jobs, ("d", "d_dis"), strict=True):
        assert f"model={model}," in job.name and "trainer.max_steps=2" in job.name, job.name
        check_outputs(job, model)


def test_training_on_odometry_data_validates_and_tests_the_poses(
    compose_train, tiny_dataset: Path, tmp_path: Path
) -> None:
    """data=synthetic_odometry: validation and test report snippet pose errors (no depth GT, no depth
    baseline) and the best checkpoint is ranked by val/ate_aligned."""
    split = tmp_path / "odom_split.txt"
    split.write_text("9 1 l\n9 2 l\n9 3 l\n")  # frames with both neighbours in the 5-frame sequence
    cfg = compose_train(
        *smoke_overrides(tiny_dataset, steps=2),
        "data=synthetic_odometry",
        f"data.train_split={split}",
        f"data.val_split={split}",
        f"data.test_split={split}",
    )
    result = run(cfg)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert {"ate_aligned", "ate_metric", "re", "ate_aligned_std"} <= set(metrics["test"])
    assert not set(DEPTH_METRIC_NAMES) & set(metrics["test"]) and metrics["baseline"] == {}
    assert metrics["test"]["ate_metric"] > 0
    assert "ate_aligned_" in Path(result["best_ckpt"]).name

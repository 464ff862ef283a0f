"""The training workflow end to end: HParams read back from the event file, progress lines, loggers by
``_target_``, the debug group, fine-tuning (``init_from``), ``ckpt_path=``, sweep folders named by their
overrides, the Optuna search, the odometry trajectory image and the lr tags."""

from __future__ import annotations

import json
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from model_configs import model_dict
from omegaconf import DictConfig
from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
from tensorboard.plugins.hparams import plugin_data_pb2

import undemon.config  # noqa: F401  (registers the schemas)
from undemon.errors import ConfigError
from undemon.train import resume_argv, run

REPO = Path(__file__).resolve().parents[1]


def smoke(data_root: Path, steps: int = 2) -> list[str]:
    return [
        "experiment=smoke",
        "model=d",
        f"data.root={data_root}",
        f"trainer.max_steps={steps}",
        f"trainer.val_check_interval={steps}",
        "trainer.log_every_n_steps=1",
        "data.batch_size=2",
        "baseline=false",
        "callbacks.image_grids=null",
    ]


def compose_train(tmp: Path, *overrides: str) -> DictConfig:
    GlobalHydra.instance().clear()
    with initialize(config_path="../conf", version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"paths.data_dir={tmp / 'data'}",
                f"paths.log_dir={tmp / 'logs'}",
                f"paths.output_dir={tmp / 'run'}",
                *overrides,
            ],
            return_hydra_config=True,
        )
    HydraConfig().set_config(cfg)
    GlobalHydra.instance().clear()
    return cfg


def events(run_dir: Path) -> list:
    return [
        e
        for f in sorted((run_dir / "tensorboard").glob("events.out.tfevents.*"))
        for e in EventFileLoader(str(f)).Load()
    ]


def hparams_plugin(run_dir: Path) -> dict[str, plugin_data_pb2.HParamsPluginData]:
    out = {}
    for event in events(run_dir):
        for value in event.summary.value:
            if value.metadata.plugin_data.plugin_name == "hparams":
                data = plugin_data_pb2.HParamsPluginData.FromString(value.metadata.plugin_data.content)
                out[data.WhichOneof("data")] = data
    return out


def scalars(run_dir: Path) -> dict[str, float]:
    out = {}
    for event in events(run_dir):
        for value in event.summary.value:
            if value.HasField("simple_value"):
                out[value.tag] = value.simple_value
            elif value.metadata.plugin_data.plugin_name == "scalars":
                out[value.tag] = float(value.tensor.float_val[0])
    return out


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> tuple[Path, dict]:
    """One finished smoke run (model d, 2 steps, TensorBoard), shared by the tests below."""
    tmp = tmp_path_factory.mktemp("finished")
    result = run(compose_train(tmp, *smoke(tiny_dataset), "tags=[workflow,smoke]"))
    return tmp / "run", result


def test_hparams_view_holds_the_final_metrics_of_a_finished_run(finished_run: tuple[Path, dict]) -> None:
    """The HParams plugin data read back from the run's event file: the config as hparams and the final
    val/test metrics as its metrics, whose scalars equal metrics.json."""
    run_dir, result = finished_run
    plugin = hparams_plugin(run_dir)
    assert {"experiment", "session_start_info", "session_end_info"} <= set(plugin)
    hparams = plugin["session_start_info"].session_start_info.hparams
    assert hparams["model.name"].string_value == "d"
    assert hparams["seed"].number_value == 0 and hparams["tags"].string_value == "workflow,smoke"
    assert hparams["data.height"].number_value == 64 and "overrides" in hparams
    tags = [info.name.tag for info in plugin["experiment"].experiment.metric_infos]
    assert "hp/test/abs_rel" in tags and "hp/val/abs_rel" in tags
    metrics = json.loads((run_dir / "metrics.json").read_text())
    values = scalars(run_dir)
    assert values["hp/test/abs_rel"] == pytest.approx(metrics["test"]["abs_rel"], rel=1e-6)
    assert values["hp/val/a1"] == pytest.approx(metrics["val"]["a1"], rel=1e-6)
    assert metrics["tags"] == ["workflow", "smoke"] and result["tags"] == ["workflow", "smoke"]


def test_config_tree_and_lr_tags(finished_run: tuple[Path, dict]) -> None:
    run_dir, _ = finished_run
    tree = (run_dir / "config_tree.txt").read_text()
    assert tree.startswith("config") and "├── model" in tree and "name: d" in tree
    # The lr tags Lightning's LearningRateMonitor logged are the ones conf/callbacks/lr_monitor.yaml names.
    documented = set(re.findall(r"lr/\w+", (REPO / "conf" / "callbacks" / "lr_monitor.yaml").read_text()))
    logged = {tag for tag in scalars(run_dir) if tag.startswith("lr")}
    assert logged == {"lr/dispnet"} and documented == {"lr/dispnet", "lr/disnet", "lr/posenet"}


def test_fine_tuning_loads_the_shared_nets_and_lists_the_fresh_ones(
    finished_run: tuple[Path, dict], tiny_dataset: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """init_from: a d checkpoint into d_dis_p: DispNet loaded, DISNet and PoseNet fresh, both logged."""
    from undemon.checkpoint import load_checkpoint, load_net_weights
    from undemon.model import UnDEMoN

    ckpt = finished_run[0] / "checkpoints" / "last.ckpt"
    state, _ = load_checkpoint(ckpt)
    model = UnDEMoN(model=model_dict("d_dis_p"), height=64, width=128)
    loaded, fresh = load_net_weights(model.nets(), state, ckpt)
    assert loaded == ["dispnet"] and fresh == {
        "disnet": "not in the checkpoint",
        "posenet": "not in the checkpoint",
    }
    assert all(torch.equal(v, state[f"dispnet.{k}"]) for k, v in model.dispnet.state_dict().items())
    # A net whose shapes differ (a 2-frame PoseNet takes 6 input channels, not 9) starts fresh, untouched.
    other = UnDEMoN(model=model_dict("d_dis_p"), height=64, width=128, num_frames=2)
    before = {k: v.clone() for k, v in other.posenet.state_dict().items()}
    full = {**state, **{f"posenet.{k}": v for k, v in model.posenet.state_dict().items()}}
    loaded, fresh = load_net_weights(other.nets(), full, ckpt)
    assert "posenet" in fresh and "shapes" in fresh["posenet"] and "posenet" not in loaded
    assert all(torch.equal(before[k], v) for k, v in other.posenet.state_dict().items())

    with caplog.at_level(logging.INFO, logger="undemon.train"):
        result = run(compose_train(tmp_path, *smoke(tiny_dataset), "model=d_dis", f"init_from={ckpt}"))
    assert result["init_from"] == str(ckpt) and result["steps"] == 2  # a new run: step 0 to 2
    text = caplog.text
    assert f"init_from {ckpt}: loaded dispnet" in text
    assert "starting fresh: disnet (not in the checkpoint)" in text
    with pytest.raises(ConfigError, match="config key 'init_from'"):
        run(compose_train(tmp_path, *smoke(tiny_dataset), f"init_from={ckpt}", f"resume={finished_run[0]}"))


def test_fast_dev_run_debug_config(tiny_dataset: Path, tmp_path: Path) -> None:
    result = run(compose_train(tmp_path, *smoke(tiny_dataset), "debug=fast_dev_run"))
    assert result["steps"] == 1 and result["test"] and result["tags"] == ["debug"]


@pytest.mark.slow
@pytest.mark.parametrize("option", ["default", "limit", "overfit", "profiler"])
def test_debug_configs(tiny_dataset: Path, tmp_path: Path, option: str) -> None:
    # The group's own settings (the command line below shortens the runs).
    group = compose_train(tmp_path, f"debug={option}")
    assert group.task_name == "debug" and group.tags == ["debug"] and group.data.num_workers == 0
    expected = {"default": 10, "limit": 6, "overfit": 60, "profiler": 20}[option]
    assert group.trainer.max_steps == expected
    shorter = [] if option == "limit" else ["trainer.max_steps=4", "trainer.val_check_interval=2"]
    base = [o for o in smoke(tiny_dataset) if not o.startswith(("trainer.max_steps", "trainer.val_check"))]
    cfg = compose_train(tmp_path, *base, f"debug={option}", *shorter)
    result = run(cfg)
    assert result["test"] and result["steps"] == (6 if option == "limit" else 4)
    if option == "limit":
        assert (cfg.trainer.limit_train_batches, cfg.trainer.limit_val_batches) == (3, 2)
    if option == "profiler":
        profile = (tmp_path / "run" / "fit-profile.txt").read_text()
        assert "training_step" in profile
    if option == "overfit":
        assert cfg.trainer.overfit_batches == 1


def test_loggers_are_built_by_target_and_checked_by_key(
    tiny_dataset: Path, tmp_path: Path, monkeypatch
) -> None:
    import importlib.util

    from undemon.train import _instantiate_loggers

    cfg = compose_train(tmp_path, *smoke(tiny_dataset), "logger=many")
    assert [type(lg).__name__ for lg in _instantiate_loggers(cfg)] == ["TensorBoardLogger", "CSVLogger"]
    bad = compose_train(tmp_path, *smoke(tiny_dataset), "+logger.mine.save_dir=x")
    with pytest.raises(ConfigError, match=r"config key 'logger\.mine': expected a node with a _target_"):
        _instantiate_loggers(bad)
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    wandb = compose_train(tmp_path, *smoke(tiny_dataset), "logger=wandb")
    with pytest.raises(ConfigError, match=r"'logger\.wandb': .* pip install 'undemon\[wandb\]'"):
        _instantiate_loggers(wandb)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wandb", "mlflow"])
def test_shipped_logger_configs_write_locally(name: str, tiny_dataset: Path, tmp_path: Path) -> None:
    """logger=wandb (offline) and logger=mlflow (local files) finish a run and hold its final metrics."""
    pytest.importorskip(name)
    os.environ.setdefault("WANDB_SILENT", "true")
    result = run(compose_train(tmp_path, *smoke(tiny_dataset), f"logger={name}"))
    assert result["test"]
    if name == "wandb":
        runs = list((tmp_path / "run" / "wandb").glob("offline-run-*"))
        assert runs and list(runs[0].glob("*.wandb"))
    else:
        metric = list((tmp_path / "logs" / "mlflow").rglob("metrics/hp/test/abs_rel"))
        assert metric, "no hp/test/abs_rel in the MLflow store"
        assert float(metric[0].read_text().split()[1]) == pytest.approx(result["test"]["abs_rel"], rel=1e-6)


def test_ckpt_path_is_the_templates_spelling_of_resume(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"x")
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "overrides.yaml").write_text("- model=d\n")
    for value in (run_dir, run_dir / "checkpoints" / "last.ckpt"):
        # The run's own overrides first, then the given ones (ckpt_path= turned into resume=).
        assert resume_argv(["train.py", f"ckpt_path={value}", "seed=1"]) == [
            "train.py",
            "model=d",
            f"resume={run_dir}",
            "seed=1",
        ]
    other = run_dir / "checkpoints" / "step_1.ckpt"
    with pytest.raises(ConfigError, match=r"config key 'ckpt_path'.*init_from"):
        resume_argv(["train.py", f"ckpt_path={other}"])
    with pytest.raises(ConfigError, match="another spelling of resume"):
        resume_argv(["train.py", f"ckpt_path={run_dir}", f"resume={run_dir}"])


def _train_py(args: list[str], cwd: Path, log: Path) -> tuple[int, str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("w") as out:  # a file, not a terminal: the progress is plain lines
        code = subprocess.run(
            [sys.executable, str(REPO / "train.py"), *args],
            cwd=cwd,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            timeout=900,
        ).returncode
    return code, log.read_text()


@pytest.mark.slow
def test_plain_progress_lines_and_continuing_with_ckpt_path(tiny_dataset: Path, tmp_path: Path) -> None:
    """Off a terminal: 'step N/M ... it/s | ETA ...' lines and one summary line per validation; then
    ``python train.py ckpt_path=RUN/checkpoints/last.ckpt`` continues that run in its directory."""
    run_dir = tmp_path / "logs" / "train" / "runs" / "first"
    common = [
        *smoke(tiny_dataset, steps=4),
        "trainer.val_check_interval=2",
        f"paths.log_dir={tmp_path / 'logs'}",
        f"paths.data_dir={tmp_path / 'data'}",
        "callbacks.progress_bar.every_n_seconds=0",
    ]
    code, text = _train_py(
        [*common, f"hydra.run.dir={run_dir}", "trainer.max_steps=2"], tmp_path, tmp_path / "a.log"
    )
    assert code == 0, text[-3000:]
    lines = re.findall(
        r"step (\d+)/2 \(\d+%\) \| train/total [\d.]+ .*\| [\d.]+ it/s \| ETA \S+ \| elapsed \S+", text
    )
    assert lines == ["1", "2"], text[-3000:]
    assert len(re.findall(r"validation at step 2: .*abs_rel [\d.]+", text)) == 1
    assert "validation at step 2" in (run_dir / "train.log").read_text()
    code, text = _train_py(
        [*common, f"ckpt_path={run_dir}/checkpoints/last.ckpt", "trainer.max_steps=4"],
        tmp_path,
        tmp_path / "b.log",
    )
    assert code == 0, text[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["steps"] == 4 and metrics["resumed_from"] == str(run_dir / "checkpoints" / "last.ckpt")
    assert re.search(r"step 4/4 \(100%\)", text)


@pytest.mark.slow
def test_sweep_jobs_are_named_by_their_overrides_and_optuna_minimises_val_abs_rel(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    sweep = tmp_path / "sweep"
    code, text = _train_py(
        [
            "-m",
            "hparams_search=optuna",
            *smoke(tiny_dataset),
            "hydra.sweeper.n_trials=2",
            "hydra.sweeper.sampler.n_startup_trials=2",
            f"hydra.sweep.dir={sweep}",
            f"paths.data_dir={tmp_path / 'data'}",
            "trainer.enable_progress_bar=false",
            "print_config=false",
        ],
        tmp_path,
        tmp_path / "optuna.log",
    )
    assert code == 0, text[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if (p / "metrics.json").is_file())
    assert len(jobs) == 2
    for job in jobs:
        assert "model.optim.lr=" in job.name and "experiment=smoke" in job.name and "/" not in job.name
    val = [json.loads((job / "metrics.json").read_text())["val"]["abs_rel"] for job in jobs]
    best = (sweep / "optimization_results.yaml").read_text()
    assert re.search(r"best_value: ([\d.e-]+)", best) and float(
        re.search(r"best_value: ([\d.e-]+)", best).group(1)
    ) == pytest.approx(min(val), rel=1e-6)


def test_odometry_runs_draw_the_validation_trajectory(tiny_dataset: Path, tmp_path: Path) -> None:
    """data=synthetic_odometry with PoseNet: TensorBoard gets val_trajectory/09 and the three lr tags."""
    split = tmp_path / "odom_split.txt"
    split.write_text("9 1 l\n9 2 l\n9 3 l\n")
    cfg = compose_train(
        tmp_path,
        *smoke(tiny_dataset),
        "model=d_dis_p",
        "data=synthetic_odometry",
        f"data.train_split={split}",
        f"data.val_split={split}",
        f"data.test_split={split}",
    )
    run(cfg)
    run_dir = tmp_path / "run"
    # EventFileLoader hands images over in their tensor form, marked by the images plugin.
    images = {
        v.tag
        for e in events(run_dir)
        for v in e.summary.value
        if v.metadata.plugin_data.plugin_name == "images"
    }
    assert "val_trajectory/09" in images
    assert {"lr/dispnet", "lr/disnet", "lr/posenet"} <= set(scalars(run_dir))

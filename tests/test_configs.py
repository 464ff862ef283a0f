"""The real Hydra config tree (conf/) composes, is typed, and fails early with a named key."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import ConfigCompositionException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from undemon.config import DataConfig, ModelConfig, to_dataclass, validate_train_config
from undemon.errors import ConfigError
from undemon.train import resume_argv

CONF = Path(__file__).resolve().parents[1] / "conf"


@pytest.fixture
def compose_train(tmp_path: Path):
    """``compose_train(*overrides) -> cfg`` on the real conf/ with every path under ``tmp_path``."""

    def _compose(*overrides: str, set_paths: bool = True) -> DictConfig:
        paths = (
            [
                f"paths.data_dir={tmp_path / 'data'}",
                f"paths.log_dir={tmp_path / 'logs'}",
                f"paths.output_dir={tmp_path / 'run'}",
            ]
            if set_paths
            else []
        )
        GlobalHydra.instance().clear()
        with initialize(config_path="../conf", version_base="1.3"):
            cfg = compose("train", overrides=[*paths, *overrides], return_hydra_config=True)
        HydraConfig().set_config(cfg)
        return cfg

    yield _compose
    GlobalHydra.instance().clear()


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def test_groups_exist() -> None:
    assert _options("model") == ["d", "d_dis", "d_dis_p"]
    assert {"synthetic", "synthetic_odometry", "kitti_eigen", "kitti_stereo", "kitti_odometry"} <= set(
        _options("data")
    )
    assert _options("eval") == ["eigen", "kitti_stereo", "odometry", "stereo_folder"]
    assert {"default", "cpu", "gpu", "ddp", "ddp_cpu"} <= set(_options("trainer"))
    assert {"tensorboard", "csv"} <= set(_options("logger"))
    assert {"paper_kitti", "synthetic", "smoke"} <= set(_options("experiment"))
    assert "ablation" in _options("hparams_search")


@pytest.mark.parametrize(
    "group", ["model", "data", "trainer", "logger", "experiment", "callbacks", "paths", "hparams_search"]
)
def test_every_group_option_composes(compose_train, group: str) -> None:
    for option in _options(group):
        cfg = compose_train(f"{group}={option}")
        # Resolve everything except Hydra's runtime-only nodes.
        OmegaConf.to_container(cfg.model, resolve=True)
        OmegaConf.to_container(cfg.data, resolve=True)
        OmegaConf.to_container(cfg.trainer, resolve=True)
        OmegaConf.to_container(cfg.logger, resolve=True)
        # The typed nodes turn into the dataclasses the code uses.
        assert isinstance(to_dataclass(cfg.model, ModelConfig), ModelConfig)
        assert isinstance(to_dataclass(cfg.data, DataConfig), DataConfig)


def test_the_three_ablations_differ_only_in_name_nets_and_the_terms_of_those_nets(compose_train) -> None:
    # Each ablation extends the previous one by its net and that net's term; every shared term, weight,
    # optimizer and metric setting comes from one place, so the rows of the paper's Table 1 compare the
    # nets and their terms and nothing else.
    models = {}
    for option in ("d", "d_dis", "d_dis_p"):
        cfg = OmegaConf.to_container(compose_train(f"model={option}").model, resolve=True)
        assert cfg.pop("name") == option
        models[option] = (cfg.pop("nets"), cfg["loss"].pop("terms"), cfg)
    assert [nets for nets, _, _ in models.values()] == [
        ["dispnet"],
        ["dispnet", "disnet"],
        ["dispnet", "disnet", "posenet"],
    ]
    terms = [terms for _, terms, _ in models.values()]
    assert list(terms[0]) == ["L1ap", "Lds", "Llr"]
    assert terms[1] == {**terms[0], "L2ap": terms[1]["L2ap"]}
    assert terms[2] == {**terms[1], "L3ap": terms[2]["L3ap"]}
    rest = [rest for _, _, rest in models.values()]
    assert rest[0] == rest[1] == rest[2]
    # ... and the YAML files state nothing but those keys.
    for option in ("d", "d_dis", "d_dis_p"):
        written = OmegaConf.load(CONF / "model" / f"{option}.yaml")
        assert set(written) - {"defaults"} == {"name", "nets", "loss"} and set(written.loss) == {"terms"}


def test_default_is_the_full_model_on_the_default_synthetic_world(compose_train) -> None:
    cfg = compose_train()
    assert cfg.model.name == "d_dis_p"
    assert list(cfg.model.nets) == ["dispnet", "disnet", "posenet"]
    assert cfg.data.synthetic.preset == "default"
    assert cfg.data.height % 32 == 0 and cfg.data.width % 32 == 0
    assert isinstance(cfg.seed, int)
    assert cfg.resume is None
    assert cfg.hydra.job.chdir is False
    # Paper defaults that the synthetic recipe keeps.
    assert list(cfg.model.optim.betas) == [0.9, 0.99]
    assert list(cfg.model.optim.milestones) == [0.6, 0.8] and cfg.model.optim.gamma == 0.5
    loss = cfg.model.loss
    weights = {name: term.weight for name, term in loss.terms.items()}
    assert weights == {"L1ap": 1.0, "L2ap": 1.0, "L3ap": 1.0, "Lds": 0.1, "Llr": 1.0}
    assert loss.num_scales == 4 and loss.terms.L3ap.form == "paper"
    validate_train_config(cfg)


def test_command_line_model_beats_the_experiment(compose_train) -> None:
    cfg = compose_train("model=d")
    assert cfg.model.name == "d" and list(cfg.model.nets) == ["dispnet"]
    # The experiment's recipe (lr, init) still applies to the chosen model.
    assert cfg.model.optim.lr == pytest.approx(1e-3)


def test_paper_recipe(compose_train) -> None:
    cfg = compose_train("experiment=paper_kitti")
    assert (cfg.data.height, cfg.data.width, cfg.data.batch_size) == (256, 512, 4)
    assert cfg.trainer.max_steps == 240_000
    assert cfg.model.optim.lr == pytest.approx(1e-4) and cfg.model.init_disp is None
    assert cfg.data.dataset._target_ == "undemon.data.datasets.KittiRawDataset" and cfg.data.synthetic is None
    assert cfg.model.name == "d_dis_p"


def test_smoke_uses_the_tiny_world(compose_train) -> None:
    cfg = compose_train("experiment=smoke")
    assert cfg.data.synthetic.preset == "tiny"
    assert cfg.trainer.max_steps <= 100


@pytest.mark.parametrize(
    "override",
    [
        "model.loss.alpha_typo=1",
        "data.hieght=64",
        "trainer.max_step=10",
        "model.optimm.lr=1",
        "paths.log_dri=/tmp",
        "model.optim.lr=fast",  # wrong type
        "data.height=sixty",
    ],
)
def test_typos_fail_at_composition(compose_train, override: str) -> None:
    with pytest.raises(ConfigCompositionException):
        compose_train(override)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["data.height=48"], "data.height"),
        (["data.width=100"], "data.width"),
        (["model=d_dis_p", "data.num_frames=1"], "data.num_frames"),
        (["model.nets=[disnet]"], "model.nets"),
        (["model.nets=[dispnet,dispnet2]"], "model.nets"),
        (["model.init_disp=0.5"], "model.init_disp"),
        (["model.optim.milestones=[0.8,0.6]"], "model.optim.milestones"),
        (["test_ckpt=first"], "test_ckpt"),
        (["num_threads=0"], "num_threads"),
        (["trainer.max_steps=-1"], "trainer.max_steps"),
    ],
)
def test_start_up_validation_names_the_key(compose_train, overrides: list[str], key: str) -> None:
    cfg = compose_train(*overrides)
    with pytest.raises(ConfigError) as info:
        validate_train_config(cfg)
    assert info.value.key == key
    assert key in str(info.value)


def test_each_data_group_brings_its_recipe(compose_train, tmp_path: Path) -> None:
    """The experiment follows the data (``optional experiment: ${data}``): the synthetic world's recipe
    applies to it alone, so another data group gets none of its values (not ``data.synthetic`` for a
    stereo folder's data node)."""
    rig = tmp_path / "rig"
    (rig / "left").mkdir(parents=True)
    cfg = compose_train("data=stereo_folder", f"data.root={rig}")
    assert cfg.hydra.runtime.choices.experiment == "stereo_folder"
    assert cfg.data.synthetic is None and cfg.data.num_frames == 1
    assert cfg.data.dataset._target_ == "undemon.data.stereo_folder.StereoFolderDataset"
    assert cfg.data.train_split is None and cfg.data.test_split is None
    # A model that suits any folder (no PoseNet); no ground truth, so validation pairs (if any) rank
    # checkpoints by their reconstruction loss.
    assert cfg.model.name == "d_dis" and list(cfg.model.nets) == ["dispnet", "disnet"]
    assert cfg.callbacks.model_checkpoint.monitor == "val/recon_bis"
    assert cfg.optimized_metric == "val/recon_bis"
    validate_train_config(cfg)
    # The command line still picks the model, e.g. for a video sequence.
    cfg = compose_train("data=stereo_folder", f"data.root={rig}", "model=d_dis_p", "data.num_frames=3")
    assert cfg.model.name == "d_dis_p" and cfg.data.num_frames == 3
    validate_train_config(cfg)
    # KITTI gets the schema's paper defaults, not the 64x128 synthetic recipe.
    cfg = compose_train("data=kitti_eigen")
    assert cfg.hydra.runtime.choices.experiment == "kitti_eigen"
    assert (cfg.data.height, cfg.data.width) == (256, 512) and cfg.model.optim.lr == pytest.approx(1e-4)
    assert cfg.data.synthetic is None and cfg.data.augment.enabled and cfg.model.init_disp is None
    # An experiment named on the command line replaces the data's recipe; a misspelt one fails at start.
    assert compose_train("experiment=smoke").data.synthetic.preset == "tiny"
    GlobalHydra.instance().clear()
    with initialize(config_path="../conf", version_base="1.3"):
        cfg = compose("train", overrides=["experiment=smok"], return_hydra_config=True)
        HydraConfig().set_config(cfg)
        with pytest.raises(ConfigError, match=r"experiment/smok\.yaml .*options: .*smoke"):
            validate_train_config(cfg)


def test_data_without_a_recipe_composes(compose_train) -> None:
    """The experiment of a data group is optional: such data trains with the schema's defaults."""
    assert "synthetic_odometry" not in _options("experiment")
    cfg = compose_train("data=synthetic_odometry")
    assert cfg.data.dataset._target_ == "undemon.data.datasets.KittiOdometryDataset"
    assert (cfg.data.height, cfg.data.width) == (256, 512) and cfg.data.synthetic.preset == "default"
    assert cfg.optimized_metric == "val/ate_aligned"
    validate_train_config(cfg)


def test_data_yamls_state_no_shared_default() -> None:
    """A data option holds its dataset (class and options), root, split lists and synthetic world; the
    shared keys' defaults live in the schema (DataConfig) and the recipes in conf/experiment/."""
    allowed = {"defaults", "dataset", "root", "train_split", "val_split", "test_split", "synthetic"}
    for option in _options("data"):
        assert set(OmegaConf.load(CONF / "data" / f"{option}.yaml")) <= allowed, option


def test_validation_reads_the_eval_keys(compose_train) -> None:
    """Training validation scores depth with the keys eval.py's eigen protocol reads (``eval.*``)."""
    cfg = compose_train("eval.max_depth=30", "eval.crop=eigen")
    assert (cfg.eval.max_depth, cfg.eval.crop) == (30.0, "eigen")
    with pytest.raises(ConfigCompositionException):
        compose_train("eval.gt_source=dense")  # training's GT source is the dataset's (data.dataset.*)
    with pytest.raises(ConfigCompositionException):
        compose_train("eval.max_dpeth=30")


def test_stereo_only_models_accept_single_frames(compose_train) -> None:
    for model in ("d", "d_dis"):
        validate_train_config(compose_train(f"model={model}", "data.num_frames=1"))


def test_run_and_sweep_dirs_come_from_paths(compose_train, tmp_path: Path) -> None:
    cfg = compose_train(set_paths=False)
    assert OmegaConf.to_container(cfg.paths)["output_dir"] == "${hydra:runtime.output_dir}"
    cfg = compose_train(f"paths.log_dir={tmp_path / 'logs'}", set_paths=False)
    run_dir = cfg.hydra.run.dir
    assert run_dir.startswith(f"{tmp_path / 'logs'}/train/runs/")
    assert cfg.hydra.sweep.dir.startswith(f"{tmp_path / 'logs'}/train/multiruns/")
    assert OmegaConf.to_container(cfg.hydra.sweep)["subdir"] == (
        "${undemon_job_dir:${hydra.job.override_dirname},${hydra.job.num}}"
    )


def test_resume_reuses_the_run_dir(compose_train, tmp_path: Path) -> None:
    old = tmp_path / "logs" / "train" / "runs" / "old"
    cfg = compose_train(f"resume={old}", f"paths.log_dir={tmp_path / 'logs'}", set_paths=False)
    assert cfg.hydra.run.dir == str(old)


def test_an_overridden_output_dir_is_hydras_run_dir_too(compose_train, tmp_path: Path) -> None:
    """Hydra writes .hydra/ (the run's config, what resume= replays) where the checkpoints go."""
    mine, old = tmp_path / "mine", tmp_path / "old"
    cfg = compose_train(f"paths.output_dir={mine}", set_paths=False)
    assert cfg.hydra.run.dir == str(mine)
    # An interpolation is resolved; resume= continues into an explicitly named directory.
    cfg = compose_train(f"paths.log_dir={tmp_path}", "paths.output_dir=${paths.log_dir}/x", set_paths=False)
    assert cfg.hydra.run.dir == str(tmp_path / "x")
    cfg = compose_train(f"resume={old}", f"paths.output_dir={mine}", set_paths=False)
    assert cfg.hydra.run.dir == str(mine)
    # hydra.run.dir named directly: paths.output_dir follows it (${hydra:runtime.output_dir}).
    cfg = compose_train(f"hydra.run.dir={mine}", set_paths=False)
    assert cfg.hydra.run.dir == str(mine)
    assert OmegaConf.to_container(cfg.paths)["output_dir"] == "${hydra:runtime.output_dir}"


def test_resume_argv_refuses_a_run_without_its_config(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"")
    with pytest.raises(ConfigError) as info:
        resume_argv(["train.py", f"resume={run_dir}"])
    assert info.value.key == "resume"
    assert f"{run_dir}/.hydra/overrides.yaml not found" in str(info.value)
    assert not (run_dir / ".hydra").exists()


def test_ablation_sweep_is_a_multirun_over_models_and_seeds(compose_train) -> None:
    cfg = compose_train("hparams_search=ablation")
    assert cfg.hydra.mode == RunMode.MULTIRUN
    params = cfg.hydra.sweeper.params
    assert params.model.split(",") == ["d", "d_dis", "d_dis_p"]
    assert params.seed.split(",") == ["0", "1", "2", "3", "4"]


def test_ddp_cpu_is_two_gloo_processes(compose_train) -> None:
    from lightning.pytorch import Trainer
    from lightning.pytorch.strategies.launchers.multiprocessing import _MultiProcessingLauncher

    from undemon.train import _trainer_kwargs

    cfg = compose_train("trainer=ddp_cpu")
    assert cfg.trainer.accelerator == "cpu" and cfg.trainer.devices == 2
    # ddp_spawn: the ranks start inside the process, so it also works in-process (pytest, notebooks).
    assert cfg.trainer.strategy == "ddp_spawn"
    trainer = Trainer(**_trainer_kwargs(cfg), logger=False)
    assert trainer.num_devices == 2 and trainer.strategy._get_process_group_backend() == "gloo"
    assert isinstance(trainer.strategy.launcher, _MultiProcessingLauncher)


def test_resume_argv_replays_the_runs_overrides(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"")
    OmegaConf.save(
        OmegaConf.create(["model=d", "trainer.max_steps=50", f"resume={run_dir}", "hparams_search=ablation"]),
        run_dir / ".hydra" / "overrides.yaml",
    )
    argv = resume_argv(["train.py", f"resume={run_dir}", "trainer.max_steps=80"])
    assert argv == [
        "train.py",
        "model=d",
        "trainer.max_steps=50",
        f"resume={run_dir}",
        "trainer.max_steps=80",
    ]
    # No resume: unchanged.
    assert resume_argv(["train.py", "model=d"]) == ["train.py", "model=d"]


def test_resume_argv_rejects_a_missing_run(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        resume_argv(["train.py", f"resume={tmp_path / 'nope'}"])
    assert info.value.key == "resume"
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match=r"last\.ckpt"):
        resume_argv(["train.py", f"resume={tmp_path / 'empty'}"])


@pytest.mark.parametrize(
    ("script", "args", "key"),
    [
        ("eval.py", ["ckpt_path=X", "eval.typo=1"], "eval.typo"),
        ("eval.py", ["ckpt_path=X", "data.hieght=64"], "data.hieght"),
        ("predict.py", ["ckpt_path=X", "input=Y", "output=Z", "typo=1"], "typo"),
        ("predict.py", ["ckpt_path=X", "input=Y", "output=Z", "+typo=1"], "typo"),
    ],
)
def test_eval_and_predict_refuse_a_misspelt_key_at_composition(
    script: str, args: list[str], key: str, tmp_path: Path
) -> None:
    import subprocess
    import sys

    root = CONF.parent
    out = subprocess.run(
        [sys.executable, str(root / script), *args, f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    text = out.stdout + out.stderr
    assert out.returncode == 1, text
    assert key.rsplit(".", 1)[-1] in text and "Traceback" not in text, text
    assert not (tmp_path / "Z").exists()  # nothing was predicted or written


def test_trainer_gpu_is_set_for_speed(compose_train, monkeypatch: pytest.MonkeyPatch) -> None:
    """``trainer=gpu`` (and the paper recipe through it): bf16 autocast, cuDNN benchmark, channels_last,
    compiled nets and losses, pinned memory, one loader worker per core but one."""
    import os

    from undemon.machine import num_workers

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(12)), raising=False)
    cfg = compose_train("experiment=paper_kitti", "data.root=/nonexistent")
    assert cfg.trainer.precision == "bf16-mixed" and cfg.trainer.benchmark is True
    assert cfg.trainer.deterministic is False and cfg.trainer.accelerator == "gpu"
    assert dict(cfg.model.speed) == {
        "channels_last": True,
        "compile_nets": True,
        "compile_losses": True,
        "compile_mode": None,
    }
    assert cfg.data.pin_memory is True and cfg.data.num_workers == 11 and cfg.data.batch_size == 4
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(64)), raising=False)
    assert num_workers() == 16
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert num_workers() == 1


@pytest.fixture
def compose_eval():
    """``compose_eval(*overrides) -> cfg`` of ``eval.py`` on the real conf/."""

    def _compose(*overrides: str) -> DictConfig:
        GlobalHydra.instance().clear()
        with initialize(config_path="../conf", version_base="1.3"):
            return compose("eval", overrides=["ckpt_path=x", "paths.output_dir=/unused", *overrides])

    yield _compose
    GlobalHydra.instance().clear()


def test_each_protocol_composes_its_own_schema(compose_eval) -> None:
    from undemon.config import PROTOCOLS, protocol_config

    for name, schema in PROTOCOLS.items():
        cfg = compose_eval(f"eval={name}")
        assert OmegaConf.get_type(cfg.eval) is schema
        assert isinstance(protocol_config(cfg.eval), schema)
    # A protocol holds its own switches only: kitti_stereo applies no crop, odometry no depth cap.
    for override in ("eval.crop=none", "eval.median_scaling=true"):
        with pytest.raises(ConfigCompositionException):
            compose_eval("eval=kitti_stereo", override)
    with pytest.raises(ConfigCompositionException):
        compose_eval("eval=odometry", "eval.max_depth=50")
    cfg = compose_eval("eval.max_depth=30", "device=cpu")
    assert cfg.eval.max_depth == 30.0 and cfg.device == "cpu"


def test_protocol_defaults_have_one_home() -> None:
    """conf/eval/<protocol>.yaml names its schema and restates none of its defaults."""
    for option in _options("eval"):
        assert set(OmegaConf.load(CONF / "eval" / f"{option}.yaml")) == {"defaults"}, option
    assert "eval" not in OmegaConf.load(CONF / "eval.yaml")

"""The logic of ``python train.py``: :func:`run` takes a composed ``train`` config and returns the metrics.

Hydra appears only in the root ``train.py`` shim (``@hydra.main``); :func:`run` works on any composed
config (the tests build one with Hydra's compose API), so it can be called in-process.

What one run does, in order:

1. start-up checks (:func:`undemon.config.validate_train_config`, and that ``paths.output_dir`` is the
   directory Hydra wrote the run's config into): a config that cannot work raises
   :class:`~undemon.errors.ConfigError` naming the key, before any file is written;
2. ``seed_everything(seed, workers=True)``;
3. the datamodule's ``prepare_data`` (generates the synthetic world when missing), on the node's local
   rank 0; the training camera (``camera_info``) goes into the model's hyperparameters;
4. ``Trainer.fit`` (from ``<resume>/checkpoints/last.ckpt`` when ``resume`` is set, or the newest intact
   checkpoint beside it when that one is damaged), then ``Trainer.test``
   on the best (or last) weights, plus the "train set mean" baseline on the same test split;
5. on global rank 0: ``metrics.json`` (atomic write) in the run directory, a metrics table on the
   console and the ``tensorboard --logdir`` command.
"""

from __future__ import annotations

import importlib.util
import io
import logging
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.types import RunMode
from lightning.pytorch import Callback, Trainer, seed_everything
from lightning.pytorch.callbacks import ModelCheckpoint, ProgressBar
from lightning.pytorch.loggers import Logger, TensorBoardLogger
from omegaconf import DictConfig, OmegaConf

from undemon.checkpoint import load_checkpoint, load_net_weights
from undemon.config import (
    DataConfig,
    DepthProtocolConfig,
    ModelConfig,
    dataclass_to_dict,
    to_dataclass,
    validate_train_config,
)
from undemon.data.datamodule import StereoDataModule
from undemon.errors import ConfigError
from undemon.eval.baseline import train_set_mean_baseline
from undemon.eval.metrics import describe_depth_protocol
from undemon.io import atomic_write_json, atomic_write_text
from undemon.machine import MachineUsage
from undemon.model import UnDEMoN
from undemon.progress import StepProgress
from undemon.report import DEPTH_METRIC_NAMES, POSE_METRIC_NAMES, config_tree, rich_table
from undemon.resilience import AtomicCheckpointIO, RNGStateCallback, choose_resume_checkpoint

log = logging.getLogger(__name__)

__all__ = ["METRICS_FILE", "hparams_of", "objective", "resume_argv", "resume_dir_of", "run"]

#: File written into the run directory at the end of a run.
METRICS_FILE = "metrics.json"
#: Where the checkpoint callback writes (``conf/callbacks``: ``${paths.output_dir}/checkpoints``).
CHECKPOINT_DIR = "checkpoints"
LAST_CKPT = "last.ckpt"
#: What Hydra writes into ``<run dir>/.hydra/``: the command-line overrides a resume replays.
OVERRIDES_FILE = "overrides.yaml"
#: Overrides that must not be replayed when resuming (they would start another run or sweep).
_NOT_REPLAYED = ("resume", "hparams_search", "hydra")
#: Nor the old run's directory: a resumed run continues in the directory ``resume=`` names, also when the
#: run folder was copied or moved since.
_NOT_REPLAYED_KEYS = ("paths.output_dir",)


# ------------------------------------------------------------------------------------------ resume
def _override_key(override: str) -> str:
    key = override.split("=", 1)[0]
    return key.lstrip("+~")


def resume_argv(argv: Sequence[str]) -> list[str]:
    """Command line for ``python train.py resume=RUN_DIR [more overrides]``.

    The resumed run's own overrides (``RUN_DIR/.hydra/overrides.yaml``) are replayed before the given
    ones, so the same config is composed (model, data, steps, seed ...) and the new ones win; ``resume``,
    ``hparams_search``, ``hydra.*`` and ``paths.output_dir`` overrides of the old run are dropped. The
    run directory itself comes from the ``undemon_run_dir`` resolver of ``conf/hydra/default.yaml``.
    Without a ``resume=`` argument, or in multirun mode, ``argv`` is returned unchanged.

    Raises:
        ConfigError: (key ``resume``) if RUN_DIR does not exist, has no checkpoint, or lacks the config
            Hydra wrote for its run (``.hydra/overrides.yaml``): composing the default config instead
            would build another model on other data. Raised before Hydra creates or overwrites anything.
    """
    argv = list(argv)
    args = argv[1:]
    if "-m" in args or "--multirun" in args:
        return argv
    args = _ckpt_path_as_resume(args)
    values = [a.split("=", 1)[1] for a in args if "=" in a and _override_key(a) == "resume"]
    if not values or values[-1] in ("null", "None", ""):
        return [argv[0], *args]
    run_dir = Path(values[-1])
    if not run_dir.is_dir():
        raise ConfigError("resume", f"{run_dir} is not a run directory")
    ckpt = run_dir / CHECKPOINT_DIR / LAST_CKPT
    if not ckpt.is_file() and not any(ckpt.parent.glob("*.ckpt")):
        raise ConfigError("resume", f"{ckpt} does not exist: nothing to resume from")
    overrides_file = run_dir / ".hydra" / OVERRIDES_FILE
    if not overrides_file.is_file():
        raise ConfigError(
            "resume",
            f"{overrides_file} not found: {run_dir} does not hold its run's config, so the run cannot be "
            "composed again (copy the run's .hydra/ folder there)",
        )
    loaded = OmegaConf.load(overrides_file)
    old = [
        str(o)
        for o in loaded
        if _override_key(str(o)).split(".")[0] not in _NOT_REPLAYED
        and _override_key(str(o)) not in _NOT_REPLAYED_KEYS
    ]
    return [argv[0], *old, *args]


def resume_dir_of(ckpt_path: str | Path) -> Path:
    """The run directory that ``ckpt_path=`` (lightning-hydra-template's spelling of ``resume``) names: the
    directory itself, or ``<run dir>`` for ``<run dir>/checkpoints/last.ckpt``.

    Raises:
        ConfigError: (key ``ckpt_path``) for any other path: resuming continues a run from its last.ckpt.
    """
    path = Path(ckpt_path)
    if path.is_dir():
        return path
    if path.name == LAST_CKPT and path.parent.name == CHECKPOINT_DIR:
        return path.parent.parent
    raise ConfigError(
        "ckpt_path",
        f"{path} is neither a run directory nor <run dir>/{CHECKPOINT_DIR}/{LAST_CKPT}: ckpt_path= continues "
        "that run (as resume=); to start a new run from a checkpoint's weights use init_from=",
    )


def _ckpt_path_as_resume(args: Sequence[str]) -> list[str]:
    """``ckpt_path=X`` -> ``resume=<run dir of X>`` (both given: a ConfigError naming ``ckpt_path``)."""
    keys = [_override_key(a) for a in args]
    if "ckpt_path" not in keys:
        return list(args)
    if "resume" in keys:
        raise ConfigError("ckpt_path", "is another spelling of resume: give one of them")
    out = []
    for arg, key in zip(args, keys, strict=True):
        value = arg.split("=", 1)[1] if "=" in arg else ""
        if key == "ckpt_path" and value not in ("null", "None", ""):
            arg = f"resume={resume_dir_of(value)}"
        out.append(arg)
    return out


def _resume_checkpoint(cfg: DictConfig, out_dir: Path) -> str | None:
    """The checkpoint ``Trainer.fit`` continues from: ``resume``'s (or, for a requeued job, the run
    directory's own) ``last.ckpt``, or the newest intact checkpoint beside it when that one is damaged
    (:func:`undemon.resilience.choose_resume_checkpoint`); ``None`` for a new run."""
    if cfg.resume in (None, "") and cfg.get("ckpt_path") not in (None, ""):
        # Composed in-process (train.py itself turns ckpt_path= into resume= before Hydra composes).
        cfg.resume = str(resume_dir_of(cfg.ckpt_path))
    if cfg.resume in (None, ""):
        # A job that SLURM requeued (submitit's max_num_timeout, a preemption) runs again with the same
        # config and run directory: it continues from its own last.ckpt instead of starting over. A new
        # run's directory is fresh, so it has none.
        own = out_dir / CHECKPOINT_DIR / LAST_CKPT
        if not own.is_file() and not any(own.parent.glob("*.ckpt")):
            return None
        log.info("the run directory already has checkpoints: continuing from them (requeued job)")
        preferred = own
    else:
        run_dir = Path(cfg.resume)
        preferred = run_dir / CHECKPOINT_DIR / LAST_CKPT
        if not preferred.is_file() and not any(preferred.parent.glob("*.ckpt")):
            raise ConfigError("resume", f"{preferred} does not exist: nothing to resume from")
        if out_dir.resolve() != run_dir.resolve():
            log.warning("resuming from %s but writing into %s (paths.output_dir)", run_dir, out_dir)
    chosen, rejected = choose_resume_checkpoint(preferred)
    for path, reason in rejected:
        log.warning("cannot resume from %s: %s", path, reason)
        _set_aside(path)
    if rejected:
        log.warning("continuing from %s instead, the newest intact checkpoint", chosen)
    return str(chosen)


def _set_aside(path: Path) -> None:
    """Rename a damaged checkpoint to ``<name>.damaged`` (kept for inspection): left in place, it would make
    Lightning write the run's next last checkpoint as ``last-v1.ckpt`` beside it."""
    if not path.is_file():
        return
    aside = path.with_name(path.name + ".damaged")
    try:
        path.replace(aside)
    except FileNotFoundError:
        return  # another rank of this run set it aside first
    log.warning("renamed %s to %s", path, aside.name)


def _check_run_dir(out_dir: Path) -> None:
    """One directory per run: ``paths.output_dir`` (checkpoints, metrics, TensorBoard) must be the
    directory Hydra writes the run's config into (``hydra.run.dir`` / the sweep job's directory), so that
    ``resume=`` finds the config beside the checkpoints. ``conf/hydra/default.yaml`` moves Hydra's run
    directory to an overridden ``paths.output_dir``; what remains are contradicting overrides."""
    if not HydraConfig.initialized():
        return
    hydra_cfg = HydraConfig.get()
    if OmegaConf.is_missing(hydra_cfg.runtime, "output_dir") or hydra_cfg.runtime.output_dir is None:
        return  # composed without a Hydra run (the compose API, as the tests do)
    hydra_dir = Path(hydra_cfg.runtime.output_dir)
    if hydra_dir.resolve() != out_dir.resolve():
        where = "the sweep job's directory" if hydra_cfg.mode == RunMode.MULTIRUN else "hydra.run.dir"
        raise ConfigError(
            "paths.output_dir",
            f"{out_dir} differs from {where} {hydra_dir}, where the run's config goes: a run's outputs "
            "and config live in one directory, so set only one of them",
        )


# ---------------------------------------------------------------------------------------- building
def _is_local_zero() -> bool:
    """Local rank 0 of this node (true before any DDP launch; children get LOCAL_RANK)."""
    return int(os.environ.get("LOCAL_RANK", "0")) == 0


#: Loggers whose package is an optional dependency: ``_target_`` module -> (package, pyproject extra).
OPTIONAL_LOGGERS: dict[str, tuple[str, str]] = {
    "lightning.pytorch.loggers.wandb": ("wandb", "wandb"),
    "lightning.pytorch.loggers.mlflow": ("mlflow", "mlflow"),
}


def _instantiate_group(cfg: DictConfig, group: str) -> list[Any]:
    """Every non-null entry of the mapping ``cfg.<group>`` instantiated by its ``_target_``, in order.

    Raises:
        ConfigError: naming ``<group>.<name>`` for an entry that is not a ``_target_`` node, whose optional
            package is not installed, or that cannot be built.
    """
    nodes = cfg.get(group) or {}
    if not isinstance(nodes, DictConfig):
        raise ConfigError(group, f"expected a mapping of name: {{_target_: ...}} entries, got {nodes!r}")
    out = []
    for name, node in nodes.items():
        key = f"{group}.{name}"
        if node is None:
            continue
        target = node.get("_target_") if isinstance(node, DictConfig) else None
        if not isinstance(target, str) or not target:
            raise ConfigError(key, f"expected a node with a _target_ (or null), got {node!r}")
        package = next((p for prefix, p in OPTIONAL_LOGGERS.items() if target.startswith(prefix)), None)
        if package is not None and importlib.util.find_spec(package[0]) is None:
            raise ConfigError(
                key, f"{target} needs the optional package {package[0]}: pip install 'undemon[{package[1]}]'"
            )
        if target.startswith("lightning.pytorch.loggers.mlflow") and str(node.get("tracking_uri")).startswith(
            "file:"
        ):
            # MLflow >= 3 refuses its file store unless asked for (conf/logger/mlflow.yaml: local files).
            os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
        try:
            out.append(hydra.utils.instantiate(node))
        except InstantiationException as err:
            cause = err.__cause__ or err
            raise ConfigError(key, f"cannot build {target}: {str(cause).splitlines()[0]}") from None
    return out


def _instantiate_callbacks(cfg: DictConfig) -> list[Callback]:
    callbacks: list[Callback] = _instantiate_group(cfg, "callbacks")
    if not cfg.trainer.enable_progress_bar:
        # trainer.enable_progress_bar=false wins over a configured progress bar (Lightning refuses both).
        return [c for c in callbacks if not isinstance(c, ProgressBar)]
    if not any(isinstance(c, ProgressBar) for c in callbacks):
        callbacks.append(StepProgress())
    return callbacks


def _instantiate_loggers(cfg: DictConfig) -> list[Logger]:
    return _instantiate_group(cfg, "logger")


def _trainer_kwargs(cfg: DictConfig) -> dict[str, Any]:
    kwargs = OmegaConf.to_container(cfg.trainer, resolve=True)
    assert isinstance(kwargs, dict)
    if kwargs.get("deterministic") is None:
        on_gpu = kwargs.get("accelerator") in ("gpu", "cuda") or (
            kwargs.get("accelerator") == "auto" and torch.cuda.is_available()
        )
        # grid_sample's CUDA backward has no deterministic kernel: warn there, enforce on the CPU.
        kwargs["deterministic"] = "warn" if on_gpu else True
    if kwargs.get("default_root_dir") is None:
        kwargs["default_root_dir"] = cfg.paths.output_dir
    if isinstance(kwargs.get("profiler"), dict):
        # conf/debug/profiler.yaml: a profiler node (Lightning takes a name or a Profiler object).
        kwargs["profiler"] = hydra.utils.instantiate(cfg.trainer.profiler)
    return kwargs


def build(cfg: DictConfig) -> tuple[StereoDataModule, UnDEMoN, Trainer]:
    """Datamodule (data prepared), model and trainer of a composed config (no fitting)."""
    data_cfg = to_dataclass(cfg.data, DataConfig)
    # Read before the (possibly long) data preparation: a bad checkpoint fails at once.
    init_state = load_checkpoint(cfg.init_from)[0] if cfg.get("init_from") else None
    datamodule = StereoDataModule(data_cfg)
    if _is_local_zero():
        datamodule.prepare_data()
    camera = datamodule.camera_info()
    model = UnDEMoN(
        model=to_dataclass(cfg.model, ModelConfig),
        height=data_cfg.height,
        width=data_cfg.width,
        num_frames=data_cfg.num_frames,
        camera={k: camera[k] for k in ("fx", "fy", "cx", "cy", "baseline")},
        data=_stored_data_config(data_cfg),
        protocol=to_dataclass(cfg.eval, DepthProtocolConfig, "eval"),
    )
    if init_state is not None:
        _init_weights(model, init_state, cfg.init_from)
    callbacks = _instantiate_callbacks(cfg)
    if not any(isinstance(c, RNGStateCallback) for c in callbacks):
        # Exact resume: every rank's RNG state goes into the checkpoint (undemon.resilience).
        callbacks.append(RNGStateCallback())
    trainer = Trainer(
        **_trainer_kwargs(cfg),
        callbacks=callbacks,
        logger=_instantiate_loggers(cfg) or False,
        # Checkpoints are written atomically (a killed write never leaves a corrupt last.ckpt).
        plugins=[AtomicCheckpointIO()],
    )
    return datamodule, model, trainer


def _stored_data_config(data: DataConfig) -> dict[str, Any]:
    """The data config kept in the checkpoint (plain containers), so that ``eval.py ckpt_path=C`` evaluates
    the test split of the data the model was trained on; the root made absolute (eval may run elsewhere)."""
    stored = dataclass_to_dict(data)
    stored["root"] = str(Path(data.root).resolve())
    return stored


def _init_weights(model: UnDEMoN, state_dict: Mapping[str, torch.Tensor], path: str) -> None:
    """Fine-tuning: load the checkpoint's weights of the nets it shares with ``model``; list both kinds."""
    loaded, fresh = load_net_weights(model.nets(), state_dict, path)
    if _is_local_zero():
        log.info("init_from %s: loaded %s", path, ", ".join(loaded) or "no net")
        if fresh:
            reasons = "; ".join(f"{net} ({why})" for net, why in fresh.items())
            log.info("init_from %s: starting fresh: %s", path, reasons)


# ----------------------------------------------------------------------------------------- outputs
#: Pose metrics of odometry validation/test (means and stds over snippets), after the depth metrics.
POSE_LOG_NAMES: tuple[str, ...] = tuple(n + s for n in POSE_METRIC_NAMES for s in ("", "_std"))


def _stage_metrics(callback_metrics: Mapping[str, Any], stage: str) -> dict[str, float]:
    """The stage's logged depth metrics (data with depth ground truth) or pose metrics (with poses)."""
    out = {}
    for name in (*DEPTH_METRIC_NAMES, *POSE_LOG_NAMES):
        value = callback_metrics.get(f"{stage}/{name}")
        if value is not None:
            out[name] = finite_or_none(float(value))
    return out


def _report(result: Mapping[str, Any], tb_dir: str | None, protocol: str) -> None:
    from rich.console import Console

    # Not a terminal (a log file, CI): rich would fall back to 80 columns and wrap the row labels.
    console = Console() if Console().is_terminal else Console(width=160)
    rows = {}
    if result.get("test"):
        rows[f"UnDEMoN ({result['model']})"] = result["test"]
    if result.get("baseline"):
        rows["train set mean"] = result["baseline"]
    test, base = result.get("test") or {}, result.get("baseline") or {}
    if rows and any(name in test for name in DEPTH_METRIC_NAMES):
        console.print(rich_table(f"Depth evaluation (test split; {protocol})", rows, DEPTH_METRIC_NAMES))
    if "ate_aligned" in test:
        console.print(
            f"snippet pose error: ATE {test['ate_aligned']:.4f} (scale-aligned), "
            f"{test['ate_metric']:.4f} m (metric), RE {test['re']:.4f} rad"
        )
    if "abs_rel" in test and base.get("abs_rel"):
        console.print(
            f"abs rel: model {test['abs_rel']:.4f} vs train-set mean {base['abs_rel']:.4f} "
            f"(ratio {test['abs_rel'] / base['abs_rel']:.3f})"
        )
    usage = result.get("machine") or {}
    steal = usage.get("steal_fraction")
    steal_text = f", {steal:.0%} of the machine's CPU stolen by the hypervisor" if steal else ""
    console.print(
        f"steps: {result['steps']}, wall time: {result['seconds']:.0f} s "
        f"(CPU {usage.get('cpu_seconds', float('nan')):.0f} s{steal_text})"
    )
    console.print(f"run directory: {result['run_dir']}  (metrics: {result['run_dir']}/{METRICS_FILE})")
    if tb_dir:
        console.print(f"TensorBoard: tensorboard --logdir {tb_dir}")


def _tensorboard_dir(trainer: Trainer) -> str | None:
    for logger in trainer.loggers:
        if isinstance(logger, TensorBoardLogger):
            return str(Path(logger.log_dir))
    return None


def _trained_steps(trainer: Trainer, last: Path) -> int:
    """Optimizer steps of the fit. Under ddp_spawn the ranks trained in spawned processes and this
    process's loops never ran (Lightning hands back the weights, the metrics and the best path, not the
    step counter), so the count comes from the last checkpoint the ranks wrote."""
    if trainer.global_step == 0 and last.is_file():
        # mmap: only the small entries are read, not the tensors.
        return int(torch.load(last, map_location="cpu", weights_only=True, mmap=True)["global_step"])
    return int(trainer.global_step)


def _final_weights(trainer: Trainer, last: Path, steps: int) -> str:
    """What the in-memory final weights are: ``last.ckpt``'s path when it was written at the final step
    (the same weights), else ``"final weights (step N)"``."""
    if last.is_file() and trainer.is_global_zero:
        saved = torch.load(last, map_location="cpu", weights_only=True, mmap=True)["global_step"]
        if int(saved) == steps:
            return str(last)
    return f"final weights (step {steps})"


def _checkpoint_callback(trainer: Trainer) -> ModelCheckpoint | None:
    return trainer.checkpoint_callback if isinstance(trainer.checkpoint_callback, ModelCheckpoint) else None


# --------------------------------------------------------------------------------------------- run
def run(cfg: DictConfig) -> dict[str, Any]:
    """Train, test and report one composed ``train`` config; returns what metrics.json holds.

    Raises:
        ConfigError: for a config that cannot work (before anything is trained or written).
        undemon.errors.UndemonError: for bad data or an aborted training (non-finite losses).
    """
    start = time.perf_counter()
    usage_start = MachineUsage.now()
    validate_train_config(cfg)
    out_dir = Path(cfg.paths.output_dir)
    _check_run_dir(out_dir)
    resume_ckpt = _resume_checkpoint(cfg, out_dir)
    if cfg.num_threads is not None:
        torch.set_num_threads(int(cfg.num_threads))
    seed_everything(int(cfg.seed), workers=True)

    if cfg.print_config and _is_local_zero() and int(os.environ.get("NODE_RANK", "0")) == 0:
        _print_config(cfg, out_dir)
    datamodule, model, trainer = build(cfg)
    tb_dir = _tensorboard_dir(trainer)
    if trainer.is_global_zero:
        log.info("run directory: %s", out_dir)
        log.info("tags: %s", ", ".join(cfg.tags) or "(none)")
        if tb_dir:
            log.info("TensorBoard: tensorboard --logdir %s", tb_dir)
    data_seconds = time.perf_counter() - start

    trainer.fit(model, datamodule=datamodule, ckpt_path=resume_ckpt)
    fit_seconds = time.perf_counter() - start - data_seconds
    val = _stage_metrics(trainer.callback_metrics, "val")

    ckpt_cb = _checkpoint_callback(trainer)
    best = ckpt_cb.best_model_path if ckpt_cb is not None and ckpt_cb.best_model_path else None
    last = out_dir / CHECKPOINT_DIR / LAST_CKPT
    result: dict[str, Any] = {
        "test": {},
        "baseline": {},
        "model": cfg.model.name,
        "nets": list(cfg.model.nets),
        "seed": int(cfg.seed),
        "tags": list(cfg.tags),
        "init_from": cfg.get("init_from"),
        # How val/test were measured (the baseline row uses the same crop, caps and ground truth).
        "protocol": dataclass_to_dict(model.protocol),
        "steps": _trained_steps(trainer, last),
        "seconds": None,
        "data_seconds": round(data_seconds, 2),
        "fit_seconds": round(fit_seconds, 2),
        "val": val,
        # Which weights the test row is of: test_ckpt (best|last) as asked, tested_ckpt the file (or the
        # in-memory final weights when no checkpoint file holds them).
        "test_ckpt": cfg.test_ckpt,
        "tested_ckpt": None,
        "best_ckpt": best,
        "last_ckpt": str(last) if last.is_file() else None,
        "run_dir": str(out_dir),
        "tensorboard_dir": tb_dir,
        "resumed_from": resume_ckpt,
    }
    dataset_class = datamodule.config.dataset_class()
    if cfg.test and datamodule.split_path("test") is None:
        # Data without a test list (a stereo folder unless data.test_split names one): nothing to test on.
        result["not_tested"] = f"{dataset_class.__name__} data without data.test_split has no test split"
        log.info("not tested: %s (eval.py scores data of its own protocols)", result["not_tested"])
    elif cfg.test:
        ckpt_path = best if cfg.test_ckpt == "best" and best else None
        result["tested_ckpt"] = ckpt_path or _final_weights(trainer, last, result["steps"])
        trainer.test(model, datamodule=datamodule, ckpt_path=ckpt_path, verbose=False)
        result["test"] = _stage_metrics(trainer.callback_metrics, "test")
        # The train-set-mean row is a depth baseline: only data with depth ground truth has one.
        if cfg.baseline and trainer.is_global_zero and "depth" in dataset_class.ground_truth_kinds:
            datamodule.setup("fit")
            datamodule.setup("test")
            result["baseline"] = train_set_mean_baseline(
                datamodule.datasets["train"], datamodule.datasets["test"], model.protocol
            )
    result["protocol"]["gt_source"] = _ground_truth_source(datamodule)
    result["seconds"] = round(time.perf_counter() - start, 2)
    result["machine"] = usage_start.since()
    _log_final_metrics(trainer, cfg, result)
    if trainer.is_global_zero:
        if cfg.test:
            atomic_write_json(out_dir / METRICS_FILE, result)
        _report(result, tb_dir, describe_depth_protocol(model.protocol, result["protocol"]["gt_source"]))
    return result


def _ground_truth_source(datamodule: StereoDataModule) -> str:
    """Where the scored ground truth came from: the test set's, else the validation set's."""
    for name in ("test", "val"):
        if name in datamodule.datasets:
            return datamodule.datasets[name].ground_truth_source
    return "none"


def objective(result: Mapping[str, Any], name: str) -> float | None:
    """The value of ``optimized_metric`` (``val/<metric>`` or ``test/<metric>``) in a run's result, the
    number ``train.py`` returns to a Hydra sweeper; ``None`` when the run did not log it."""
    stage, _, metric = name.partition("/")
    value = (result.get(stage) or {}).get(metric)
    return None if value is None else float(value)


#: Config sections that describe the run (the others say where files go or what is drawn).
_HPARAM_SECTIONS = ("model", "data", "trainer")


def hparams_of(cfg: DictConfig) -> dict[str, Any]:
    """The composed config as flat hyperparameters (``model.optim.lr``, ``data.height`` ...) plus
    ``seed``, ``tags``, ``init_from`` and the command-line ``overrides`` (what tells sweep jobs apart)."""
    params: dict[str, Any] = {}

    def flatten(prefix: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                flatten(f"{prefix}.{key}", item)
        else:
            params[prefix] = value if isinstance(value, (int, float, str, bool)) else str(value)

    for section in _HPARAM_SECTIONS:
        flatten(section, OmegaConf.to_container(cfg[section], resolve=True))
    params.update(seed=int(cfg.seed), tags=",".join(cfg.tags), init_from=str(cfg.get("init_from")))
    if HydraConfig.initialized():
        params["overrides"] = " ".join(HydraConfig.get().overrides.task) or "(none)"
    return params


def _log_final_metrics(trainer: Trainer, cfg: DictConfig, result: Mapping[str, Any]) -> None:
    """The last validation's and the test's metrics as ``hp/val/<m>``, ``hp/test/<m>``: with the flat
    config into TensorBoard's HParams view (one row per run, so sweep jobs compare side by side), as plain
    metrics into every other logger. Loggers write on rank 0 only."""
    metrics = {
        f"hp/{stage}/{name}": value
        for stage in ("val", "test")
        for name, value in (result.get(stage) or {}).items()
        if value is not None and not name.endswith("_std")
    }
    if not metrics:
        return
    params = hparams_of(cfg)
    for logger in trainer.loggers:
        if isinstance(logger, TensorBoardLogger):
            logger.log_hyperparams(params, metrics=metrics, step=trainer.global_step)
        else:
            logger.log_metrics(metrics, step=trainer.global_step)
        logger.save()


def _print_config(cfg: DictConfig, out_dir: Path) -> None:
    """The composed config as a rich tree on the console and in ``<run dir>/config_tree.txt``."""
    from rich.console import Console

    tree = config_tree(cfg, first=("task_name", "tags", "seed", "model", "data", "trainer"))
    Console().print(tree)
    console = Console(record=True, width=120, file=io.StringIO())
    console.print(tree)
    atomic_write_text(out_dir / "config_tree.txt", console.export_text())


def finite_or_none(value: float) -> float | None:
    """JSON-safe float (NaN/inf -> None)."""
    return value if math.isfinite(value) else None

"""Typed configuration schemas (dataclasses) for ``train.py``, registered in Hydra's ConfigStore.

``conf/train.yaml`` lists ``train_schema`` (:class:`TrainConfig`) first in its defaults list, so every
group option (``model/``, ``data/``, ``trainer/``, ``logger/``, ``paths/``) and every ``experiment/``
patch is merged *into a typed node*: a misspelt key (``model.loss.lambda_lr_typo=1``, ``data.hieght=64``)
or a wrongly typed value fails at composition, before anything runs. ``callbacks`` is the one untyped
mapping (each entry is an instantiable ``_target_`` node owned by ``conf/callbacks/``).

Importing this module registers the schemas and the ``undemon_run_dir`` / ``undemon_cpu_precision``
resolvers; ``train.py`` and the tests import it before composing.

Checks that need more than one value (image size divisible by 32, PoseNet needs ``num_frames >= 2``, an
allowed net combination, ...) live in :func:`validate_train_config` and raise
:class:`~undemon.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from undemon.data.datamodule import DataConfig
from undemon.errors import ConfigError

__all__ = [
    "NETS",
    "CSVLoggerConfig",
    "CameraInfo",
    "DataConfig",
    "LoggerConfig",
    "LossConfig",
    "LrMultConfig",
    "MetricsConfig",
    "ModelConfig",
    "OptimConfig",
    "PathsConfig",
    "TensorBoardLoggerConfig",
    "TrainConfig",
    "TrainerConfig",
    "register_configs",
    "validate_train_config",
]

#: The networks a model may own. DispNet is always required; DISNet and PoseNet are optional.
NETS: tuple[str, ...] = ("dispnet", "disnet", "posenet")
#: Input sizes must be multiples of this (five stride-2 encoder stages).
SIZE_MULTIPLE = 32


# --------------------------------------------------------------------------------------------- model
@dataclass
class LossConfig:
    """Loss weights of the paper's eq. (losses); every term is summed over ``num_scales`` scales.

    ``L = λ¹ap·L¹ap + λ²ap·L²ap + λ³ap·L³ap + Σ_s (λ_ds/2^s)·L_ds,s + λ_lr·L_lr`` where
    ``L¹ap`` (bilinear sampler), ``L²ap`` (DISNet) and ``L_ds``, ``L_lr`` sum the left and right views.
    """

    num_scales: int = 4
    lambda_ap1: float = 1.0  # bilinear-sampler (BIS) stereo reconstruction L1ap
    lambda_ap2: float = 1.0  # DISNet stereo reconstruction L2ap (only with DISNet)
    lambda_ap3: float = 1.0  # temporal reconstruction L3ap (only with PoseNet)
    lambda_ds: float = 0.1  # smoothness base weight: scale s gets lambda_ds / 2^s (paper)
    lambda_lr: float = 1.0  # left-right disparity consistency
    alpha: float = 0.85  # SSIM weight of the appearance loss (L1 gets 1 - alpha)
    charb_alpha: float = 0.45  # generalised Charbonnier exponent
    charb_eps: float = 1e-3  # generalised Charbonnier epsilon
    #: Leave out of L1ap the pixels whose match lies outside the other view (the left image's left strip
    #: of width d_l·W, the right image's right strip), found with the disparity detached. The paper
    #: (like monodepth) averages over every pixel; those pixels can only be matched against the sampler's
    #: zero padding, which drags their disparity towards 0 (the dark strip at the left edge).
    mask_out_of_view: bool = False


@dataclass
class LrMultConfig:
    """Per-net learning-rate multipliers (one optimizer parameter group per existing net)."""

    dispnet: float = 1.0
    disnet: float = 1.0
    posenet: float = 1.0


@dataclass
class OptimConfig:
    """Adam with the paper's piecewise-constant schedule (halved at 3/5 and 4/5 of the total steps)."""

    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.99)
    eps: float = 1e-8
    weight_decay: float = 0.0
    #: Fractions of the total optimizer steps at which the learning rate is multiplied by ``gamma``.
    milestones: list[float] = field(default_factory=lambda: [0.6, 0.8])
    gamma: float = 0.5
    #: Total optimizer steps the milestones refer to; ``None`` = ``trainer.max_steps`` or, without
    #: ``max_steps``, Lightning's ``estimated_stepping_batches``.
    total_steps: int | None = None
    lr_mult: LrMultConfig = field(default_factory=LrMultConfig)
    #: ``torch.optim.Adam(fused=...)``: one kernel for the whole update (CPU and CUDA); ``None`` = PyTorch's
    #: default (the multi-tensor ``foreach`` path on CUDA, per-parameter loops on CPU).
    fused: bool | None = None


@dataclass
class MetricsConfig:
    """Depth evaluation protocol for validation/test (``undemon.eval.depth.DepthMetrics``)."""

    crop: str = "garg"  # garg | eigen | none
    min_depth: float = 1e-3
    max_depth: float = 80.0
    median_scaling: bool = False
    #: monodepth's flip post-processing (``eval.post_process`` of eval.py) for validation and test.
    post_process: bool = False


@dataclass
class SpeedConfig:
    """Speed options that leave the training maths unchanged (measured in benchmarks/README.md).

    ``channels_last``: the nets' weights (and hence their activations) in NHWC, the layout oneDNN and
    cuDNN convolutions prefer, especially in bf16. ``compile_nets`` / ``compile_losses``:
    ``torch.compile`` of each net (in place, so checkpoints keep their keys) and of the appearance and
    smoothness losses (fuses their chains of elementwise SSIM/Charbonnier operations into a few
    kernels; shapes are compiled dynamically, so the four scales share one graph per function; the
    warps stay eager, they were slower compiled). Compilation costs tens of
    seconds to minutes before the first step (cached on disk for later runs), so it pays off for long
    runs only. ``compile_mode``: ``torch.compile``'s ``mode`` (``None`` = default).
    """

    channels_last: bool = False
    compile_nets: bool = False
    compile_losses: bool = False
    compile_mode: str | None = None


@dataclass
class ModelConfig:
    """Which nets exist and how they are trained (the three ablations are ``conf/model/*.yaml``)."""

    #: Label used in metrics.json and tables (``d``, ``d_dis``, ``d_dis_p``).
    name: str = "d_dis_p"
    #: Nets to build: ``dispnet`` plus optionally ``disnet`` (adds L2ap) and ``posenet`` (adds L3ap).
    nets: list[str] = field(default_factory=lambda: list(NETS))
    max_disp: float = 0.3  # DispNet output range, fraction of width (paper: 0.3)
    init_disp: float | None = None  # DispNet output-bias initialisation, see DispNet; None = max_disp/2
    pose_scale: float = 0.1  # PoseNet output scale
    #: Abort training after this many consecutive non-finite losses (each one skips its step).
    nonfinite_patience: int = 5
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)


@dataclass
class CameraInfo:
    """Training camera, stored in the checkpoint for prediction: intrinsics normalised by the image
    size (``fx/W``, ``fy/H``, ``cx/W``, ``cy/H``) and the stereo baseline in metres."""

    fx: float = 0.58
    fy: float = 1.92
    cx: float = 0.5
    cy: float = 0.5
    baseline: float = 0.54


# ------------------------------------------------------------------------------------------- trainer
@dataclass
class TrainerConfig:
    """The ``lightning.Trainer`` arguments the project uses (typed, so a misspelt flag fails)."""

    accelerator: str = "auto"
    devices: Any = "auto"
    strategy: Any = "auto"
    num_nodes: int = 1
    precision: Any = "32-true"
    max_steps: int = -1
    max_epochs: int | None = None
    min_steps: int | None = None
    val_check_interval: Any = None
    check_val_every_n_epoch: int | None = 1
    num_sanity_val_steps: int | None = None
    log_every_n_steps: int | None = 50
    limit_train_batches: Any = None
    limit_val_batches: Any = None
    limit_test_batches: Any = None
    accumulate_grad_batches: int = 1
    gradient_clip_val: float | None = None
    gradient_clip_algorithm: str | None = None
    #: True / False / "warn" / None. None = True on CPU, "warn" on GPU (grid_sample's CUDA backward has
    #: no deterministic kernel), resolved in ``undemon.train``.
    deterministic: Any = None
    benchmark: bool | None = None
    sync_batchnorm: bool = False
    use_distributed_sampler: bool = True
    enable_progress_bar: bool = True
    enable_model_summary: bool = True
    enable_checkpointing: bool | None = None
    detect_anomaly: bool = False
    fast_dev_run: Any = False
    profiler: str | None = None
    default_root_dir: str | None = None


# -------------------------------------------------------------------------------------------- logger
@dataclass
class TensorBoardLoggerConfig:
    _target_: str = "lightning.pytorch.loggers.TensorBoardLogger"
    save_dir: str = "${paths.output_dir}"
    #: Fixed name + empty version: the event files go to ``<run dir>/tensorboard`` and a resumed run
    #: appends to the same directory, so its curves continue.
    name: str = "tensorboard"
    version: str = ""
    default_hp_metric: bool = False
    log_graph: bool = False
    prefix: str = ""


@dataclass
class CSVLoggerConfig:
    _target_: str = "lightning.pytorch.loggers.CSVLogger"
    save_dir: str = "${paths.output_dir}"
    name: str = "csv"
    version: str = ""
    prefix: str = ""
    flush_logs_every_n_steps: int = 100


@dataclass
class LoggerConfig:
    """Loggers to attach (a ``null`` entry is off); ``logger=tensorboard`` (default), ``csv``, ``many``."""

    tensorboard: TensorBoardLoggerConfig | None = None
    csv: CSVLoggerConfig | None = None


# --------------------------------------------------------------------------------------------- paths
@dataclass
class PathsConfig:
    """Every path the run reads or writes is derived from these."""

    #: Project root: ``$UNDEMON_ROOT`` (the root ``train.py`` sets it to its own folder) or the cwd.
    root_dir: str = "${oc.env:UNDEMON_ROOT,.}"
    data_dir: str = "${paths.root_dir}/data"
    log_dir: str = "${paths.root_dir}/logs"
    #: The run directory: metrics.json, checkpoints/, tensorboard/, .hydra/ all go here.
    output_dir: str = "${hydra:runtime.output_dir}"


# ---------------------------------------------------------------------------------------------- root
@dataclass
class TrainConfig:
    """The primary config of ``train.py`` (``conf/train.yaml``)."""

    task_name: str = "train"
    #: Seed of ``seed_everything(seed, workers=True)``.
    seed: int = 0
    #: ``null`` or the directory of an earlier run: the run continues there from
    #: ``checkpoints/last.ckpt`` with that run's overrides (``hydra.run.dir`` is set to it).
    resume: str | None = None
    #: Test after training and write metrics.json.
    test: bool = True
    #: Weights to test: ``best`` (the checkpoint callback's best, falling back to the current weights)
    #: or ``last`` (the weights at the end of training).
    test_ckpt: str = "best"
    #: Add the "train set mean" baseline row (per-pixel mean of the training ground truth; depth data only).
    baseline: bool = True
    #: ``torch.set_num_threads`` for the training process (``null`` = PyTorch's default, one per core).
    num_threads: int | None = None
    model: ModelConfig = MISSING
    data: DataConfig = MISSING
    trainer: TrainerConfig = MISSING
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    callbacks: dict[str, Any] = field(default_factory=dict)
    paths: PathsConfig = MISSING


def _run_dir(resume: str | None, default: str) -> str:
    """``hydra.run.dir``: the resumed run's directory if ``resume`` is set, else the fresh default."""
    return str(resume) if resume not in (None, "", "None", "null") else default


def cpu_precision() -> str:
    """``trainer.precision`` for a CPU run: ``bf16-mixed`` where the CPU has native bf16 matrix units
    (AMX or AVX512-BF16, where bf16 convolutions run ~2.5x faster than fp32), else ``32-true`` (without
    them bf16 is emulated and slower). Used as ``${undemon_cpu_precision:}``."""
    import torch

    native = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    return "bf16-mixed" if native else "32-true"


#: The validation metric that ranks checkpoints, by ``data.mode``: odometry data has GT poses, not depth.
VAL_MONITORS: dict[str, str] = {"odometry": "val/ate_aligned"}
DEFAULT_VAL_MONITOR = "val/abs_rel"


def val_monitor(mode: str) -> str:
    """``callbacks.model_checkpoint.monitor`` for a data mode (``${undemon_val_monitor:${data.mode}}``)."""
    return VAL_MONITORS.get(mode, DEFAULT_VAL_MONITOR)


def checkpoint_filename(mode: str) -> str:
    """Checkpoint file name template naming the monitored metric, e.g. ``step_0000400-abs_rel_0.1666``
    (``${undemon_checkpoint_filename:${data.mode}}``; the key is spelled out because it has a "/")."""
    key = val_monitor(mode)
    return f"step_{{step:07d}}-{key.split('/')[-1]}_{{{key}:.4f}}"


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore and register the ``undemon_*`` resolvers (idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    if not OmegaConf.has_resolver("undemon_run_dir"):
        OmegaConf.register_new_resolver("undemon_run_dir", _run_dir)
    if not OmegaConf.has_resolver("undemon_cpu_precision"):
        OmegaConf.register_new_resolver("undemon_cpu_precision", cpu_precision)
    if not OmegaConf.has_resolver("undemon_val_monitor"):
        OmegaConf.register_new_resolver("undemon_val_monitor", val_monitor)
    if not OmegaConf.has_resolver("undemon_checkpoint_filename"):
        OmegaConf.register_new_resolver("undemon_checkpoint_filename", checkpoint_filename)


register_configs()


# -------------------------------------------------------------------------------------- validation
def to_dataclass(cfg: DictConfig | dict | Any, cls: type) -> Any:
    """A plain dataclass instance of ``cls`` from a (typed) DictConfig, a mapping or an instance."""
    if isinstance(cfg, cls):
        return cfg
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    merged = OmegaConf.merge(OmegaConf.structured(cls), cfg)
    return OmegaConf.to_object(merged)


def validate_model_config(
    model: ModelConfig, height: int, width: int, num_frames: int, prefix: str = "model"
) -> None:
    """Raise :class:`ConfigError` naming the key for a model config that cannot work."""
    nets = list(model.nets)
    for net in nets:
        if net not in NETS:
            raise ConfigError(f"{prefix}.nets", f"unknown net '{net}' (known: {', '.join(NETS)})")
    if len(set(nets)) != len(nets):
        raise ConfigError(f"{prefix}.nets", f"a net is listed twice: {nets}")
    if "dispnet" not in nets:
        raise ConfigError(f"{prefix}.nets", f"every model needs 'dispnet' (got {nets})")
    for key, size in (("data.height", height), ("data.width", width)):
        if size <= 0 or size % SIZE_MULTIPLE:
            raise ConfigError(key, f"must be a positive multiple of {SIZE_MULTIPLE}, got {size}")
    if "posenet" in nets and num_frames < 2:
        raise ConfigError(
            "data.num_frames",
            f"PoseNet (model.nets contains 'posenet') needs snippets of >= 2 frames, got {num_frames}; "
            "use model=d or model=d_dis, or set data.num_frames=3",
        )
    compile_modes = (None, "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
    if model.speed.compile_mode not in compile_modes:
        raise ConfigError(
            f"{prefix}.speed.compile_mode",
            f"must be one of {compile_modes}, got {model.speed.compile_mode!r}",
        )
    loss = model.loss
    if not 1 <= loss.num_scales <= 4:
        raise ConfigError(
            f"{prefix}.loss.num_scales", f"must be 1..4 (the nets' outputs), got {loss.num_scales}"
        )
    for name in ("lambda_ap1", "lambda_ap2", "lambda_ap3", "lambda_ds", "lambda_lr", "charb_eps"):
        if getattr(loss, name) < 0:
            raise ConfigError(f"{prefix}.loss.{name}", f"must be >= 0, got {getattr(loss, name)}")
    if not 0.0 <= loss.alpha <= 1.0:
        raise ConfigError(f"{prefix}.loss.alpha", f"must lie in [0, 1], got {loss.alpha}")
    if not 0.0 < model.max_disp:
        raise ConfigError(f"{prefix}.max_disp", f"must be > 0, got {model.max_disp}")
    if model.init_disp is not None and not 0.0 < model.init_disp < model.max_disp:
        raise ConfigError(
            f"{prefix}.init_disp",
            f"must lie in (0, max_disp={model.max_disp}) or be null, got {model.init_disp}",
        )
    if model.nonfinite_patience < 1:
        raise ConfigError(f"{prefix}.nonfinite_patience", f"must be >= 1, got {model.nonfinite_patience}")
    optim = model.optim
    if not optim.lr > 0:
        raise ConfigError(f"{prefix}.optim.lr", f"must be > 0, got {optim.lr}")
    if len(optim.betas) != 2 or not all(0.0 <= b < 1.0 for b in optim.betas):
        raise ConfigError(f"{prefix}.optim.betas", f"two values in [0, 1) expected, got {list(optim.betas)}")
    if any(not 0.0 <= m <= 1.0 for m in optim.milestones) or list(optim.milestones) != sorted(
        optim.milestones
    ):
        raise ConfigError(
            f"{prefix}.optim.milestones",
            f"increasing fractions of the total steps in [0, 1] expected, got {list(optim.milestones)}",
        )
    if not 0.0 < optim.gamma:
        raise ConfigError(f"{prefix}.optim.gamma", f"must be > 0, got {optim.gamma}")
    if optim.total_steps is not None and optim.total_steps < 1:
        raise ConfigError(f"{prefix}.optim.total_steps", f"must be >= 1 or null, got {optim.total_steps}")
    for net in NETS:
        mult = getattr(optim.lr_mult, net)
        if mult < 0:
            raise ConfigError(f"{prefix}.optim.lr_mult.{net}", f"must be >= 0, got {mult}")


def validate_train_config(cfg: DictConfig) -> None:
    """Start-up checks of a composed ``train`` config; raise :class:`ConfigError` naming the key."""
    model = to_dataclass(cfg.model, ModelConfig)
    data = cfg.data
    validate_model_config(model, int(data.height), int(data.width), int(data.num_frames))
    trainer = cfg.trainer
    if (trainer.max_steps is None or trainer.max_steps < 0) and trainer.max_epochs is None:
        raise ConfigError("trainer.max_steps", "set trainer.max_steps (or trainer.max_epochs)")
    if trainer.max_steps == 0:
        raise ConfigError("trainer.max_steps", "must be > 0 (or -1 with trainer.max_epochs)")
    if cfg.num_threads is not None and cfg.num_threads < 1:
        raise ConfigError("num_threads", f"must be >= 1 or null, got {cfg.num_threads}")
    if cfg.test_ckpt not in ("best", "last"):
        raise ConfigError("test_ckpt", f"'best' or 'last' expected, got {cfg.test_ckpt!r}")


def dataclass_to_dict(obj: Any) -> dict[str, Any]:
    """``dataclasses.asdict`` with tuples turned into lists (plain, YAML/JSON-safe containers)."""

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value

    return plain(dataclasses.asdict(obj))

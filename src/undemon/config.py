"""Every configuration schema of the project (typed dataclasses) and the checks of their values.

One home for the schemas of ``train.py`` (:class:`TrainConfig`: model, data with its augmentation and
synthetic world, trainer, logger, paths), ``eval.py`` (:class:`EvalRunConfig` with the protocol
:class:`EvalConfig`), ``predict.py`` (:class:`PredictConfig`) and ``undemon-export``
(:class:`ExportConfig`). Each primary YAML (``conf/train.yaml``, ``eval.yaml``, ``predict.yaml``) lists
its schema first in its defaults list, so every group option and override is merged *into a typed
node*: a misspelt key (``model.loss.alpha_typo=1``, ``data.hieght=64``, ``eval.typo=1``) or a
wrongly typed value fails at composition, before anything runs. ``callbacks``, ``logger`` and
``model.loss.terms`` are the untyped mappings: each entry is an instantiable ``_target_`` node (owned by
``conf/callbacks/``, ``conf/logger/``, ``conf/model/``), checked when it is built.

The entry points call :func:`undemon.resolvers.register_configs` (these schemas and the ``undemon_*``
resolvers) before Hydra composes; tests do the same in ``tests/conftest.py``.

Checks that need more than one value (image size divisible by 32, PoseNet needs ``num_frames >= 2``, an
allowed net combination, ...) live in :func:`validate_train_config` and raise
:class:`~undemon.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from undemon.errors import ConfigError

__all__ = [
    "NETS",
    "AugmentConfig",
    "CameraInfo",
    "DataConfig",
    "EvalConfig",
    "EvalRunConfig",
    "ExportConfig",
    "LossConfig",
    "LrMultConfig",
    "MetricsConfig",
    "ModelConfig",
    "OptimConfig",
    "PathsConfig",
    "PredictConfig",
    "SyntheticConfig",
    "TrainConfig",
    "TrainerConfig",
    "to_dataclass",
    "validate_train_config",
]

#: The networks a model may own. DispNet is always required; DISNet and PoseNet are optional.
NETS: tuple[str, ...] = ("dispnet", "disnet", "posenet")


# --------------------------------------------------------------------------------------------- model
@dataclass
class LossConfig:
    """The loss: the terms the model sums (``terms``) and the settings their maps share.

    ``terms`` maps a term's name (its TensorBoard tag ``train/<name>``) to an instantiable node with its
    ``weight``: ``{L1ap: {_target_: undemon.terms.BilinearStereoAppearance, weight: 1.0}, ...}``
    (:func:`undemon.terms.build_terms`). ``conf/model/*.yaml`` lists the paper's terms of each ablation;
    a term of your own is one more entry (docs/extending.md).
    """

    num_scales: int = 4
    alpha: float = 0.85  # SSIM weight of the appearance maps (L1 gets 1 - alpha)
    charb_alpha: float = 0.45  # generalised Charbonnier exponent
    charb_eps: float = 1e-3  # generalised Charbonnier epsilon
    terms: dict[str, Any] = field(default_factory=dict)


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
    """Depth evaluation protocol (:class:`~undemon.eval.metrics.DepthMetrics`): validation and test during
    training (``model.metrics``) and, extended by :class:`EvalConfig`, ``eval.py``."""

    crop: str = "garg"  # garg | eigen | none
    min_depth: float = 1e-3
    max_depth: float = 80.0
    median_scaling: bool = False
    #: monodepth's flip post-processing (``eval.post_process`` of eval.py) for validation and test.
    post_process: bool = False


@dataclass
class SpeedConfig:
    """Speed options that leave the training maths unchanged (their effect: benchmarks/README.md).

    ``channels_last``: the nets' weights (and hence their activations) in NHWC, the layout oneDNN and
    cuDNN convolutions prefer, especially in bf16. ``compile_nets`` / ``compile_losses``:
    ``torch.compile`` of each net (in place, so checkpoints keep their keys) and of the appearance and
    smoothness losses (fuses their chains of elementwise SSIM/Charbonnier operations into a few
    kernels; shapes are compiled dynamically, so the four scales share one graph per function; the
    warps stay eager, which runs them faster than compiled). Compilation costs tens of seconds to
    minutes before the first step (cached on disk for later runs), so it pays off for long runs only.
    ``compile_mode``: ``torch.compile``'s ``mode`` (``None`` = default).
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


# ---------------------------------------------------------------------------------------------- data
#: Data modes: KITTI raw drives, KITTI 2015 stereo, odometry sequences, a folder of your own stereo pairs.
DATA_MODES: tuple[str, ...] = ("raw", "kitti_stereo", "odometry", "stereo_folder")
#: The modes the synthetic world has data for (one sub-folder each, ``undemon.synth.planner.SUBTREES``).
SYNTHETIC_MODES: tuple[str, ...] = ("raw", "kitti_stereo", "odometry")


def _deprecated_value(key: str, value: str, aliases: dict[str, str]) -> str:
    """The current spelling of a renamed value, with a warning naming the key."""
    if value in aliases:
        warnings.warn(
            f"config key '{key}': {value!r} is deprecated, use {aliases[value]!r}",
            DeprecationWarning,
            stacklevel=3,
        )
        return aliases[value]
    return value


@dataclass
class AugmentConfig:
    """Probabilities and ranges of :class:`Augmenter` (defaults = the paper)."""

    enabled: bool = True
    flip_p: float = 0.5
    crop_p: float = 0.5
    crop_scale: tuple[float, float] = (0.8, 1.0)
    color_p: float = 0.5
    gamma: tuple[float, float] = (0.8, 1.2)
    brightness: tuple[float, float] = (0.5, 2.0)
    color: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self) -> None:
        # OmegaConf / YAML hand over lists: store tuples so the config is hashable and printable as-is.
        for name in ("crop_scale", "gamma", "brightness", "color"):
            setattr(self, name, tuple(getattr(self, name)))

    def validate(self, prefix: str = "data.augment") -> None:
        """Raise :class:`ConfigError` (naming ``prefix.<field>``) for a value that cannot work."""
        for name in ("flip_p", "crop_p", "color_p"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"{prefix}.{name}", f"a probability in [0, 1] expected, got {p}")
        for name in ("crop_scale", "gamma", "brightness", "color"):
            value = getattr(self, name)
            if len(value) != 2 or not 0.0 < value[0] <= value[1]:
                raise ConfigError(
                    f"{prefix}.{name}", f"a range [lo, hi] with 0 < lo <= hi expected, got {value}"
                )
        if self.crop_scale[1] > 1.0:
            raise ConfigError(f"{prefix}.crop_scale", f"crop sizes are fractions <= 1, got {self.crop_scale}")


@dataclass
class SyntheticConfig:
    """Generate the synthetic world at ``root`` when missing (:func:`undemon.synth.writer.generate`)."""

    preset: str = "default"
    seed: int = 0


@dataclass
class DataConfig:
    """Configuration of :class:`~undemon.data.datamodule.KittiDataModule` (the ``data`` group).

    Attributes:
        root: dataset root (see :mod:`undemon.data.datamodule`; the synthetic world's root with
            ``synthetic``).
        mode: ``raw`` | ``kitti_stereo`` | ``odometry`` | ``stereo_folder`` (:data:`DATA_MODES`).
        train_split, val_split, test_split: split lists (``None`` = the mode's default, see
            :func:`undemon.data.datamodule.default_splits`; a ``None``
            default val/test split means no such loader).
        height, width: network resolution, multiples of 32.
        num_frames: temporal snippet length for training/validation (1 = stereo only, 2 = ``t, t+1``,
            3 = ``t-1, t, t+1``; odometry also takes larger odd lengths).
        test_num_frames: snippet length of the test loader; ``None`` = 1 for depth (raw, kitti_stereo,
            stereo_folder) and ``num_frames`` for odometry (pose evaluation).
        image_ext: ``png`` | ``jpg`` | ``auto`` (whichever exists, PNG first).
        gt_source: raw-mode val/test depth GT: ``lidar_x`` (the protocol's LiDAR GT), ``camera_z`` (the
            same scan, camera depth), ``dense`` (``proj_depth/groundtruth``) or ``none``.
        batch_size: samples per device and step (all loaders).
        num_workers, pin_memory: DataLoader settings (pinning only when CUDA is available).
        check_files: resolve every image of every split at setup, so a missing file fails at once.
        cache_mb: decoded, resized images kept in memory per dataset and loader worker (LRU), in MB;
            0 = decode every time. Worth it when the images at network size fit (the synthetic world).
        augment: :class:`AugmentConfig` for training batches.
        synthetic: :class:`SyntheticConfig`, or ``None`` for real data.
    """

    root: str = "data/synthetic"
    mode: str = "raw"
    train_split: str | None = None
    val_split: str | None = None
    test_split: str | None = None
    height: int = 256
    width: int = 512
    num_frames: int = 3
    test_num_frames: int | None = None
    image_ext: str = "auto"
    gt_source: str = "lidar_x"
    batch_size: int = 8
    num_workers: int = 4
    pin_memory: bool = True
    check_files: bool = True
    cache_mb: float = 0.0
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    synthetic: SyntheticConfig | None = None

    def validate(self, prefix: str = "data") -> None:
        """Raise :class:`ConfigError` naming the first key whose value cannot work."""
        # Imported here so that composing a config (and --help) does not import torch.
        from undemon.kitti.files import IMAGE_EXTS
        from undemon.kitti.lidar import GT_SOURCES

        self.mode = _deprecated_value(f"{prefix}.mode", self.mode, {"stereo2015": "kitti_stereo"})
        self.gt_source = _deprecated_value(f"{prefix}.gt_source", self.gt_source, {"velodyne": "lidar_x"})
        if self.mode not in DATA_MODES:
            raise ConfigError(f"{prefix}.mode", f"expected one of {DATA_MODES}, got {self.mode!r}")
        for key in ("height", "width"):
            check_network_size(f"{prefix}.{key}", getattr(self, key))
        # Odometry snippets may be longer (SfMLearner's 5-frame pose evaluation); depth modes use <= 3.
        allowed = "1, 2 or an odd number" if self.mode == "odometry" else "1, 2 or 3"
        for key in ("num_frames", "test_num_frames"):
            value = getattr(self, key)
            if value is None and key == "test_num_frames":
                continue
            valid = isinstance(value, int) and value >= 1
            valid = valid and (value <= 3 or (self.mode == "odometry" and value % 2 == 1))
            if not valid:
                raise ConfigError(f"{prefix}.{key}", f"{allowed} expected in {self.mode} mode, got {value}")
        if self.image_ext not in (*IMAGE_EXTS, "auto"):
            raise ConfigError(
                f"{prefix}.image_ext", f"expected 'png', 'jpg' or 'auto', got {self.image_ext!r}"
            )
        if self.gt_source not in (*GT_SOURCES, "none"):
            raise ConfigError(
                f"{prefix}.gt_source", f"expected one of {(*GT_SOURCES, 'none')}, got {self.gt_source!r}"
            )
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise ConfigError(f"{prefix}.batch_size", f"a positive integer expected, got {self.batch_size}")
        if self.cache_mb < 0:
            raise ConfigError(f"{prefix}.cache_mb", f"a size in MB >= 0 expected, got {self.cache_mb}")
        if not isinstance(self.num_workers, int) or self.num_workers < 0:
            raise ConfigError(
                f"{prefix}.num_workers", f"a non-negative integer expected, got {self.num_workers}"
            )
        self.augment.validate(f"{prefix}.augment")
        if self.synthetic is not None and self.mode not in SYNTHETIC_MODES:
            raise ConfigError(f"{prefix}.synthetic", f"the synthetic world has no {self.mode!r} data")
        if self.synthetic is None and not Path(self.root).is_dir():
            hint = (
                "data.root=DIR: a folder with left/, right/ and calib.yaml (undemon.data.stereo_folder)"
                if self.mode == "stereo_folder"
                else "set data.synthetic to generate a world there"
            )
            raise ConfigError(f"{prefix}.root", f"{self.root} does not exist ({hint})")


# ------------------------------------------------------------------------------------------- trainer
@dataclass
class TrainerConfig:
    """The ``lightning.Trainer`` arguments the project uses (typed, so a misspelt flag fails), with the
    project's defaults: one device, steps rather than epochs as in the paper, the outputs in the run
    directory. The ``trainer`` group's options (``conf/trainer/``) state what differs."""

    accelerator: str = "auto"
    devices: Any = 1
    strategy: Any = "auto"
    num_nodes: int = 1
    precision: Any = "32-true"
    #: The paper's 240K iterations; ``-1`` with ``max_epochs`` for an epoch-based run.
    max_steps: int = 240000
    max_epochs: int | None = None
    min_steps: int | None = None
    #: Validate every N optimizer steps, independent of the epoch length (hence no per-epoch check).
    val_check_interval: Any = 2000
    check_val_every_n_epoch: int | None = None
    num_sanity_val_steps: int | None = 1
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
    overfit_batches: Any = 0.0
    #: ``null``, a Lightning profiler name (``simple``, ``advanced``, ``pytorch``) or an instantiable
    #: ``_target_`` node (``conf/debug/profiler.yaml`` writes its report into the run directory).
    profiler: Any = None
    default_root_dir: str | None = "${paths.output_dir}"


# --------------------------------------------------------------------------------------------- paths
@dataclass
class PathsConfig:
    """Every path the run reads or writes is derived from these (the ``paths`` group states what differs)."""

    #: Project root: ``$UNDEMON_ROOT`` (the root ``train.py`` sets it to its own folder), else the cwd.
    root_dir: str = "${oc.env:UNDEMON_ROOT,.}"
    #: Datasets (the synthetic world is generated under ``data_dir/synthetic/<preset>``).
    data_dir: str = "${paths.root_dir}/data"
    #: Runs: ``log_dir/<task_name>/runs/<date>_<time>``; sweeps:
    #: ``log_dir/<task_name>/multiruns/<date>_<time>/<job>``.
    log_dir: str = "${paths.root_dir}/logs"
    #: This run's directory (Hydra's run or sweep-job dir): metrics.json, checkpoints/, tensorboard/,
    #: .hydra/. Overriding it (``paths.output_dir=DIR``) moves Hydra's run dir there too
    #: (``conf/hydra/default.yaml``).
    output_dir: str = "${hydra:runtime.output_dir}"


# ---------------------------------------------------------------------------------------------- eval
#: Evaluation protocols (the ``eval`` config group) and the data mode each one reads.
PROTOCOLS: tuple[str, ...] = ("eigen", "kitti_stereo", "odometry", "stereo_folder")
PROTOCOL_MODES: dict[str, str] = {
    "eigen": "raw",
    "kitti_stereo": "kitti_stereo",
    "odometry": "odometry",
    "stereo_folder": "stereo_folder",
}
DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")
#: DispNet inference backends (:func:`undemon.inference.prepare_dispnet`; ``auto`` picks one per device).
INFERENCE_BACKENDS: tuple[str, ...] = ("auto", "eager", "jit", "compile", "onnxruntime")
#: Inference precisions, spelled as Lightning's ``trainer.precision``.
INFERENCE_PRECISIONS: tuple[str, ...] = ("32-true", "bf16-mixed")
#: monodepth's fixed KITTI-2015 stereo baseline in metres (the per-image calibrations give 0.532-0.537).
MD1_STEREO_BASELINE = 0.54


@dataclass
class EvalConfig(MetricsConfig):
    """Protocol settings of ``eval.py`` (the ``eval`` config group); defaults = the paper's MD1 protocol.

    The depth keys (``crop``, ``min_depth``, ``max_depth``, ``median_scaling``, ``post_process``) are
    :class:`MetricsConfig`'s, the protocol validation uses during training.

    Attributes:
        protocol: ``eigen`` | ``kitti_stereo`` | ``odometry`` | ``stereo_folder`` (:data:`PROTOCOLS`;
            ``stereo_folder``: EPE, bad-1/2/3 px and D1 against the folder's ``disp/``).
        gt_source: Eigen-split GT, ``lidar_x`` (the protocol: LiDAR-x depth) | ``camera_z`` | ``dense``.
        gt: deprecated spelling of ``gt_source``.
        save_predictions: write ``disparities.npy`` (and ``disparities_pp.npy``).
        snippet_length: odometry snippet length (3 as the paper's Table 3, 5 as SfMLearner/monodepth2).
        stereo_baseline: KITTI-2015 baseline in metres (MD1: 0.54); ``None`` = each image's calibration.
        batch_size, num_workers: model-pass loader.
        device: ``auto`` (CUDA when available) | ``cpu`` | ``cuda``.
        backend, precision: how the DispNet runs (:func:`undemon.inference.prepare_dispnet`; ``auto`` =
            the fastest measured backend of the device, float32).
        gt_cache_dir: where the Eigen GT is cached per split (``None``: computed, not cached).
        method: label of our row in the markdown table.
        sequence_metrics, segment_lengths, segment_step: odometry's whole-sequence metrics
            (:func:`undemon.eval.pose.sequence_metrics`).
    """

    protocol: str = "eigen"
    gt_source: str = "lidar_x"
    gt: str | None = None
    save_predictions: bool = False
    snippet_length: int = 3
    stereo_baseline: float | None = MD1_STEREO_BASELINE
    batch_size: int = 8
    num_workers: int = 0
    device: str = "auto"
    backend: str = "auto"
    precision: str = "32-true"
    gt_cache_dir: str | None = None
    method: str = "ours"
    #: odometry: whole-sequence ATE / RPE (Umeyama alignment, through evo) and KITTI's t_rel / r_rel of
    #: the chained trajectory, besides the snippet errors.
    sequence_metrics: bool = True
    #: KITTI odometry segment lengths in metres (the devkit: 100, 200, ..., 800) and the step between
    #: segment start frames (the devkit: 10).
    segment_lengths: list[float] = field(default_factory=lambda: [100.0 * k for k in range(1, 9)])
    segment_step: int = 10

    def validate(self, prefix: str = "eval") -> None:
        """Raise :class:`ConfigError` naming the first setting that cannot work."""
        from undemon.eval.metrics import CROPS
        from undemon.kitti.lidar import GT_SOURCES

        if self.gt is not None:
            warnings.warn(
                f"config key '{prefix}.gt' is deprecated, use '{prefix}.gt_source'",
                DeprecationWarning,
                stacklevel=2,
            )
            self.gt_source, self.gt = self.gt, None
        choices = {
            "protocol": PROTOCOLS,
            "crop": CROPS,
            "gt_source": GT_SOURCES,
            "device": DEVICES,
            "backend": INFERENCE_BACKENDS,
            "precision": INFERENCE_PRECISIONS,
        }
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"{prefix}.{key}", f"expected one of {allowed}, got {getattr(self, key)!r}")
        if not 0 < self.min_depth < self.max_depth:
            raise ConfigError(f"{prefix}.max_depth", f"need 0 < min_depth < max_depth, got {self.max_depth}")
        if self.snippet_length < 2:
            raise ConfigError(f"{prefix}.snippet_length", f"at least 2 frames, got {self.snippet_length}")
        if self.stereo_baseline is not None and self.stereo_baseline <= 0:
            raise ConfigError(
                f"{prefix}.stereo_baseline", f"positive metres or null, got {self.stereo_baseline}"
            )
        for key in ("batch_size", "num_workers"):
            if getattr(self, key) < (1 if key == "batch_size" else 0):
                raise ConfigError(f"{prefix}.{key}", f"got {getattr(self, key)}")
        if not self.segment_lengths or any(length <= 0 for length in self.segment_lengths):
            raise ConfigError(
                f"{prefix}.segment_lengths",
                f"positive lengths in metres expected, got {self.segment_lengths}",
            )
        if self.segment_step < 1:
            raise ConfigError(f"{prefix}.segment_step", f"at least 1 frame, got {self.segment_step}")


@dataclass
class EvalRunConfig:
    """The primary config of ``eval.py`` (``conf/eval.yaml``)."""

    task_name: str = "eval"
    #: A checkpoint written by ``train.py``.
    ckpt_path: str = MISSING
    #: A split file overriding the data config's test split.
    split: str | None = None
    #: ``null``: the data the checkpoint was trained on (stored in its hyper_parameters), its test split.
    data: DataConfig | None = None
    #: Changes to the checkpoint's data config when ``data`` is ``null`` (eval.py turns ``data.KEY=V``
    #: into ``++data_overrides.KEY=V`` then), e.g. ``{"root": "/elsewhere"}``.
    data_overrides: dict[str, Any] = field(default_factory=dict)
    eval: EvalConfig = field(default_factory=EvalConfig)
    paths: PathsConfig = MISSING


# ------------------------------------------------------------------------------------------- predict
@dataclass
class PredictConfig:
    """The primary config of ``predict.py`` (``conf/predict.yaml``); see :func:`undemon.predict.run`."""

    #: A checkpoint written by train.py (any ablation: d, d_dis, d_dis_p).
    ckpt_path: str = MISSING
    #: An image, a folder of png/jpg/jpeg images, a multi-frame gif/tiff, or a video.
    input: str = MISSING
    #: The folder for ``<stem>_disp.png``, ``<stem>_depth.png`` (and ``.npy`` with ``save_npy``);
    #: ``predict.py`` defaults to a new ``predictions/<date>_<time>`` per run.
    output: str = MISSING
    batch_size: int = 4
    #: monodepth's flip post-processing (doubles the compute).
    post_process: bool = False
    #: Also write float32 disparity (fraction of the width) and depth (m) at the input size.
    save_npy: bool = False
    #: Focal length in px at the input size; ``null``: ``calib``, else the training fx scaled to the
    #: input width.
    focal: float | None = None
    #: A KITTI ``calib_cam_to_cam.txt``: ``P_rect_02[0,0]`` rescaled by ``W_input / S_rect_02`` width.
    calib: str | None = None
    #: Metres; ``null``: the checkpoint's training baseline (what the network learned).
    baseline: float | None = None
    #: ``auto`` | ``cpu`` | ``cuda``.
    device: str = "auto"
    #: :func:`undemon.inference.prepare_dispnet`: ``auto`` = the device's fastest backend, else ``eager``
    #: | ``jit`` | ``compile`` | ``onnxruntime``.
    backend: str = "auto"
    #: ``32-true`` | ``bf16-mixed`` (bf16 convolutions: faster on CPUs with AMX, ~1e-3 off).
    precision: str = "32-true"
    #: A progress bar over the frames.
    progress: bool = True
    #: Also write ``<stem>.ply``: a coloured point cloud in metres (camera frame: x right, y down, z
    #: forward) of every pixel with a depth in ``(0, ply_max_depth]``.
    save_ply: bool = False
    #: Metres; farther pixels (and the sky) are left out of the point cloud.
    ply_max_depth: float = 80.0


# -------------------------------------------------------------------------------------------- export
@dataclass
class ExportConfig:
    """The ``key=value`` arguments of ``undemon-export``."""

    ckpt_path: str = MISSING
    format: str = "onnx"
    #: default: next to the checkpoint, ``<ckpt stem>_dispnet.onnx`` / ``.pt``
    output: str | None = None
    #: default: the training size from the checkpoint
    height: int | None = None
    width: int | None = None
    all_scales: bool = False
    opset: int = 17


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
    #: lightning-hydra-template's spelling of ``resume``: a run directory or its
    #: ``checkpoints/last.ckpt`` (``train.py`` turns it into ``resume=<run dir>``).
    ckpt_path: str | None = None
    #: ``null`` or a checkpoint whose weights start a *new* run (fine-tuning): the nets present in the
    #: checkpoint and in this model are loaded, the others start fresh; optimizer and step start anew.
    init_from: str | None = None
    #: Labels of the run: in metrics.json, the loggers (wandb tags, TensorBoard hparams) and the log.
    tags: list[str] = field(default_factory=lambda: ["dev"])
    #: Print the composed config as a tree at start (and save it as ``config_tree.txt`` in the run dir).
    print_config: bool = True
    #: The metric ``train.py`` returns (the objective of a Hydra sweeper such as Optuna): ``val/<name>``
    #: (the last validation) or ``test/<name>``.
    optimized_metric: str = "${undemon_val_monitor:${data.mode}}"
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
    #: Loggers by name, each an instantiable ``_target_`` node (``conf/logger/``) or ``null`` (off).
    logger: dict[str, Any] = field(default_factory=dict)
    #: Callbacks by name, each an instantiable ``_target_`` node (``conf/callbacks/``) or ``null``.
    callbacks: dict[str, Any] = field(default_factory=dict)
    paths: PathsConfig = MISSING


#: The validation metric that ranks checkpoints, by ``data.mode``: odometry data has GT poses, not depth.
#: A stereo folder has no ground truth: its validation pairs (``data.val_split``) rank checkpoints by
#: their reconstruction loss; without them only ``last.ckpt`` is written, at the end of training.
VAL_MONITORS: dict[str, str] = {"odometry": "val/ate_aligned", "stereo_folder": "val/recon_bis"}
DEFAULT_VAL_MONITOR = "val/abs_rel"


def val_monitor(mode: str) -> str:
    """``callbacks.model_checkpoint.monitor`` for a data mode (``${undemon_val_monitor:${data.mode}}``)."""
    return VAL_MONITORS.get(mode, DEFAULT_VAL_MONITOR)


def checkpoint_filename(mode: str) -> str:
    """Checkpoint file name template naming the monitored metric, e.g. ``step_0000400-abs_rel_0.1666``
    (``${undemon_checkpoint_filename:${data.mode}}``; the key is spelled out because it has a "/")."""
    key = val_monitor(mode)
    return f"step_{{step:07d}}-{key.split('/')[-1]}_{{{key}:.4f}}"


# -------------------------------------------------------------------------------------- validation
def to_dataclass(cfg: DictConfig | Mapping[str, Any] | Any, cls: type, prefix: str = "") -> Any:
    """A plain dataclass instance of ``cls`` from a (typed) DictConfig, a mapping or an instance.

    OmegaConf does the typing: an unknown key or a value of the wrong type is a :class:`ConfigError`
    naming the full key (``prefix.key``).
    """
    if isinstance(cfg, cls):
        return cfg
    try:
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        merged = OmegaConf.merge(OmegaConf.structured(cls), cfg)
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise config_error(err, prefix) from None


def config_error(err: OmegaConfBaseException, prefix: str = "") -> ConfigError:
    """A :class:`ConfigError` naming the key of an OmegaConf error (``prefix.full_key``)."""
    key = str(getattr(err, "full_key", None) or getattr(err, "key", None) or "?")
    return ConfigError(f"{prefix}.{key}" if prefix else key, str(err).splitlines()[0])


def check_network_size(key: str, value: Any) -> int:
    """``value`` if it is a positive multiple of the networks' size multiple, else a ConfigError."""
    from undemon.nets.layers import SIZE_MULTIPLE  # here: composing a config does not import torch

    if isinstance(value, bool) or not isinstance(value, int) or value <= 0 or value % SIZE_MULTIPLE:
        raise ConfigError(key, f"must be a positive multiple of {SIZE_MULTIPLE}, got {value}")
    return value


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
    check_network_size("data.height", height)
    check_network_size("data.width", width)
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
    if loss.charb_eps < 0:
        raise ConfigError(f"{prefix}.loss.charb_eps", f"must be >= 0, got {loss.charb_eps}")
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
    if cfg.get("init_from") and (cfg.resume or cfg.get("ckpt_path")):
        raise ConfigError(
            "init_from",
            "starts a new run from a checkpoint's weights, resume / ckpt_path continue one: give one",
        )
    stage, _, metric = str(cfg.optimized_metric).partition("/")
    if stage not in ("val", "test") or not metric:
        raise ConfigError(
            "optimized_metric", f"'val/<metric>' or 'test/<metric>' expected, got {cfg.optimized_metric!r}"
        )


def dataclass_to_dict(obj: Any) -> dict[str, Any]:
    """``dataclasses.asdict`` with tuples turned into lists (plain, YAML/JSON-safe containers)."""

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value

    return plain(dataclasses.asdict(obj))
